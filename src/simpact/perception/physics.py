"""Physical parameters through the paper's questions Q2 to Q5 (Q1 lives in ``objects.py``).

Each question has a strict reply schema (finite numbers, closed choices, ``extra="forbid"``). Numbers outside
their physically valid range are clamped into it, and every clamp is recorded (:class:`Clamp`).

Where the answers come from:
- ``vlm=None``: the offline table, :func:`offline_physics_answer` (also what the offline VLM backend calls);
- a backend whose reply is *unusable* falls back to the table, with the reason recorded. Unusable means:
  ``reply.parsed`` is not an instance of the question's schema and ``reply.text`` does not validate against it
  either, or the backend raised a :class:`~simpact.errors.VLMError` (retries and repairs exhausted). Any other
  exception (a programming error, a transport error the backend chose not to wrap) propagates.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, ValidationError

from simpact.core.scene import Material
from simpact.errors import VLMError
from simpact.perception.objects import ObjectQuery
from simpact.vlm.protocol import VLMBackend, VLMRequest


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


F = Annotated[float, AfterValidator(_finite)]
_STRICT = ConfigDict(frozen=True, extra="forbid")
Question = Literal["Q2", "Q3", "Q4", "Q5"]


class RigidAnswer(BaseModel):
    """Q2: mass and friction of a rigid object (and its centre of mass offset in the body frame)."""

    model_config = _STRICT
    mass_kg: F
    friction: F
    com_offset_m: tuple[F, F, F] = (0.0, 0.0, 0.0)


class SolverAnswer(BaseModel):
    """Q3: projective dynamics for stiff deformables (rope), MPM for soft or granular matter."""

    model_config = _STRICT
    solver: Literal["pd", "mpm"]


class PDAnswer(BaseModel):
    """Q4: parameters of a projective-dynamics body."""

    model_config = _STRICT
    youngs_modulus_pa: F
    poisson_ratio: F
    density_kg_m3: F


class MPMAnswer(BaseModel):
    """Q5: MPM material and its parameters; friction angle and yield stress are optional."""

    model_config = _STRICT
    material: Literal["jelly", "metal", "sand", "foam", "plasticine"]
    youngs_modulus_pa: F
    poisson_ratio: F
    density_kg_m3: F
    friction_angle_deg: F | None = None
    yield_stress_pa: F | None = None


SCHEMAS: dict[Question, type[BaseModel]] = {"Q2": RigidAnswer, "Q3": SolverAnswer, "Q4": PDAnswer, "Q5": MPMAnswer}

# Physically valid ranges (inclusive), SI units. Poisson's ratio stays below 0.5 (incompressible limit).
RANGES: dict[str, tuple[float, float]] = {
    "mass_kg": (0.005, 20.0),
    "friction": (0.05, 2.0),
    "youngs_modulus_pa": (1e2, 2e11),
    "poisson_ratio": (0.0, 0.49),
    "density_kg_m3": (10.0, 20000.0),
    "friction_angle_deg": (0.0, 60.0),
    "yield_stress_pa": (1.0, 1e9),
}
_COM_LIMIT_M = 0.05

QUESTIONS: dict[Question, str] = {
    "Q2": "For rigid {obj}, predict its mass (kg) and friction coefficient against a wooden table.",
    "Q3": "For deformable {obj}, decide whether to use Projective Dynamics ('pd') or the Material Point Method "
    "('mpm') based on the stiffness of the object.",
    "Q4": "For {obj} simulated with Projective Dynamics, determine Young's modulus (Pa), Poisson's ratio and mass "
    "density (kg/m^3).",
    "Q5": "For {obj} simulated with the Material Point Method, first determine its material type from {{jelly, "
    "metal, sand, foam, plasticine}}. Then output Young's modulus (Pa), Poisson's ratio, mass density (kg/m^3) "
    "and, optionally, the friction angle (degrees) and yield stress (Pa).",
}
SYSTEM_PROMPT = (
    "You estimate physical parameters of objects on a table for a physics simulator. Answer with one JSON object "
    "that follows the given schema, in SI units."
)

# Offline answers: (name pattern, rigid Q2, deformable (Q3 solver, Q4/Q5 answer)). First match wins, so the
# specific entries come before the generic ones.
_RIGID_TABLE: list[tuple[str, RigidAnswer]] = [
    (r"pocky", RigidAnswer(mass_kg=0.07, friction=0.4)),
    (r"carton", RigidAnswer(mass_kg=0.2, friction=0.45)),
    (r"bowl", RigidAnswer(mass_kg=0.15, friction=0.45)),
    (r"bottle", RigidAnswer(mass_kg=0.3, friction=0.4)),
    (r"can\b|cup|mug|jar", RigidAnswer(mass_kg=0.25, friction=0.45)),
    (r"brown box|cardboard", RigidAnswer(mass_kg=0.35, friction=0.55)),
    (r"box|block|cube|book", RigidAnswer(mass_kg=0.25, friction=0.5)),
    (r"ball|sphere|apple", RigidAnswer(mass_kg=0.15, friction=0.6)),
]
_RIGID_DEFAULT = RigidAnswer(mass_kg=0.2, friction=0.5)
_PD_TABLE: list[tuple[str, PDAnswer]] = [
    (r"rope|cable|string|cord", PDAnswer(youngs_modulus_pa=1e6, poisson_ratio=0.3, density_kg_m3=1100.0)),
]
_MPM_TABLE: list[tuple[str, MPMAnswer]] = [
    (r"play-?doh|dough|clay|plasticine", MPMAnswer(material="plasticine", youngs_modulus_pa=2e5, poisson_ratio=0.4,
                                                   density_kg_m3=1500.0, yield_stress_pa=3e3)),
    (r"bean|rice|sand|grain|sugar|salt", MPMAnswer(material="sand", youngs_modulus_pa=3e5, poisson_ratio=0.3,
                                                   density_kg_m3=650.0, friction_angle_deg=30.0)),
    (r"foam|sponge", MPMAnswer(material="foam", youngs_modulus_pa=5e4, poisson_ratio=0.2, density_kg_m3=100.0)),
    (r"metal|wire|foil", MPMAnswer(material="metal", youngs_modulus_pa=1e9, poisson_ratio=0.3,
                                   density_kg_m3=2700.0, yield_stress_pa=1e6)),
]
_MPM_DEFAULT = MPMAnswer(material="jelly", youngs_modulus_pa=1e5, poisson_ratio=0.35, density_kg_m3=1000.0)
_PD_DEFAULT = _PD_TABLE[0][1]


def _lookup(table, name: str, default):
    return next((ans for pat, ans in table if re.search(pat, name, re.IGNORECASE)), default)


def offline_physics_answer(question: Question, object_name: str) -> BaseModel:
    """The offline answer to ``question`` (Q2 to Q5) for ``object_name``, from a table of common materials."""
    if question == "Q2":
        return _lookup(_RIGID_TABLE, object_name, _RIGID_DEFAULT)
    if question == "Q3":
        pd_match = any(re.search(p, object_name, re.IGNORECASE) for p, _ in _PD_TABLE)
        return SolverAnswer(solver="pd" if pd_match else "mpm")
    if question == "Q4":
        return _lookup(_PD_TABLE, object_name, _PD_DEFAULT)
    if question == "Q5":
        return _lookup(_MPM_TABLE, object_name, _MPM_DEFAULT)
    raise ValueError(f"unknown question {question!r}; valid: Q2, Q3, Q4, Q5 (Q1 is offline_objects_answer)")


@dataclass(frozen=True)
class Clamp:
    """One out-of-range answer and the value it was clamped to."""

    object_name: str
    question: str
    field: str
    answered: float
    clamped_to: float
    valid_range: tuple[float, float]


@dataclass(frozen=True)
class ObjectPhysics:
    """The physical parameters of one object and where each answer came from."""

    name: str
    kind: Literal["rigid", "deformable"]
    mass_kg: float | None = None
    friction: float | None = None
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    solver: Literal["pd", "mpm"] | None = None
    material: Material | None = None
    clamps: tuple[Clamp, ...] = ()
    sources: tuple[tuple[str, str], ...] = ()  # (question, "vlm" | "offline" | "offline-fallback: why")


def _clamp(ans: BaseModel, obj: str, q: str, clamps: list[Clamp]) -> BaseModel:
    upd = {}
    for fname, (lo, hi) in RANGES.items():
        v = getattr(ans, fname, None)
        if v is None:
            continue
        c = float(np.clip(v, lo, hi))
        if c != v:
            clamps.append(Clamp(obj, q, fname, float(v), c, (lo, hi)))
            upd[fname] = c
    if isinstance(ans, RigidAnswer):
        com = tuple(float(np.clip(v, -_COM_LIMIT_M, _COM_LIMIT_M)) for v in ans.com_offset_m)
        if com != tuple(ans.com_offset_m):
            clamps.append(Clamp(obj, q, "com_offset_m", float(np.max(np.abs(ans.com_offset_m))),
                                _COM_LIMIT_M, (-_COM_LIMIT_M, _COM_LIMIT_M)))
            upd["com_offset_m"] = com
    return ans.model_copy(update=upd) if upd else ans


def ask(question: Question, query: ObjectQuery, vlm: VLMBackend | None, image: np.ndarray | None,
        instruction: str = "") -> tuple[BaseModel, str]:
    """Ask one question about one object; returns the (unclamped) answer and its source."""
    schema = SCHEMAS[question]
    if vlm is None:
        return offline_physics_answer(question, query.name), "offline"
    req = VLMRequest(
        role="physics", system=SYSTEM_PROMPT, text=QUESTIONS[question].format(obj=f"'{query.name}'"),
        images=(image,) if image is not None else (), schema=schema,
        context={"question": question, "object_name": query.name, "object_kind": query.kind,
                 "instruction": instruction},
    )
    try:
        reply = vlm.complete(req)
    except VLMError as exc:
        return offline_physics_answer(question, query.name), f"offline-fallback: backend failed ({exc})"
    if isinstance(reply.parsed, schema):
        return reply.parsed, "vlm"
    try:
        return schema.model_validate_json(reply.text), "vlm"
    except (ValidationError, ValueError) as exc:
        why = str(exc).splitlines()[0]
        return offline_physics_answer(question, query.name), f"offline-fallback: reply not usable ({why})"


def physical_parameters(query: ObjectQuery, vlm: VLMBackend | None = None, image: np.ndarray | None = None,
                        instruction: str = "") -> ObjectPhysics:
    """Q2 for a rigid object; Q3 then Q4 or Q5 for a deformable one. Clamped into the valid ranges."""
    clamps: list[Clamp] = []
    sources: list[tuple[str, str]] = []

    def q(question: Question) -> BaseModel:
        ans, src = ask(question, query, vlm, image, instruction)
        sources.append((question, src))
        return _clamp(ans, query.name, question, clamps)

    if query.kind == "rigid":
        a = q("Q2")
        return ObjectPhysics(query.name, "rigid", mass_kg=a.mass_kg, friction=a.friction,
                             com_offset_m=tuple(a.com_offset_m), clamps=tuple(clamps), sources=tuple(sources))
    solver = q("Q3").solver
    if solver == "pd":
        a = q("Q4")
        mat = Material(model="rope", youngs_modulus_pa=a.youngs_modulus_pa, poisson_ratio=a.poisson_ratio,
                       density_kg_m3=a.density_kg_m3)
    else:
        a = q("Q5")
        mat = Material(model=a.material, youngs_modulus_pa=a.youngs_modulus_pa, poisson_ratio=a.poisson_ratio,
                       density_kg_m3=a.density_kg_m3, friction_angle_deg=a.friction_angle_deg,
                       yield_stress_pa=a.yield_stress_pa)
    return ObjectPhysics(query.name, "deformable", solver=solver, material=mat, clamps=tuple(clamps),
                         sources=tuple(sources))
