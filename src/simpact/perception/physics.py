"""Physical parameters through the paper's questions Q2 to Q5 (Q1 lives in ``objects.py``).

Each question has a strict reply schema (finite numbers, closed choices, ``extra="forbid"``). Numbers outside
their physically valid range are clamped into it, and every clamp is recorded (:class:`Clamp`).

Where the answers come from:
- ``vlm=None``: the same request goes to the default backend (the offline stand-in, whose answers are a table of
  common materials, ``simpact.offline.answers``);
- a backend whose reply is *unusable* falls back to the default backend, with the reason recorded. Unusable means:
  ``reply.parsed`` is not an instance of the question's schema and ``reply.text`` does not validate against it
  either, or the backend raised a :class:`~simpact.errors.VLMError` (retries and repairs exhausted). Any other
  exception (a programming error, a transport error the backend chose not to wrap) propagates.

``physical_parameters_many`` asks about several objects at once: each distinct query once (the members of a
plural reference share one query, so one Q2), the objects concurrently (each object's own Q3 -> Q4/Q5 chain in
order). The caller's backend bounds how many calls are in flight.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Annotated, Any, Literal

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
    friction: F = 0.5  # Coulomb, against the table (docs/contacts.md); asked like Q2's


class MPMAnswer(BaseModel):
    """Q5: MPM material and its parameters; friction angle and yield stress are optional."""

    model_config = _STRICT
    material: Literal["jelly", "metal", "sand", "foam", "plasticine"]
    youngs_modulus_pa: F
    poisson_ratio: F
    density_kg_m3: F
    friction_angle_deg: F | None = None
    yield_stress_pa: F | None = None
    friction: F = 0.5  # Coulomb, against the table (the pads bring their own; docs/contacts.md)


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
    "Q4": "For {obj} simulated with Projective Dynamics, determine Young's modulus (Pa), Poisson's ratio, mass "
    "density (kg/m^3) and its friction coefficient against a wooden table.",
    "Q5": "For {obj} simulated with the Material Point Method, first determine its material type from {{jelly, "
    "metal, sand, foam, plasticine}}. Then output Young's modulus (Pa), Poisson's ratio, mass density (kg/m^3) "
    "and, optionally, the friction angle (degrees) and yield stress (Pa); and its friction coefficient against a "
    "wooden table.",
}
SYSTEM_PROMPT = (
    "You estimate physical parameters of objects on a table for a physics simulator. Answer with one JSON object "
    "that follows the given schema, in SI units."
)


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
    upd: dict[str, Any] = {}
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
            clamps.append(
                Clamp(
                    obj,
                    q,
                    "com_offset_m",
                    float(np.max(np.abs(ans.com_offset_m))),
                    _COM_LIMIT_M,
                    (-_COM_LIMIT_M, _COM_LIMIT_M),
                )
            )
            upd["com_offset_m"] = com
    return ans.model_copy(update=upd) if upd else ans


def ask(
    question: Question, query: ObjectQuery, vlm: VLMBackend | None, image: np.ndarray | None, instruction: str = ""
) -> tuple[BaseModel, str]:
    """Ask one question about one object; returns the (unclamped) answer and its source."""
    schema = SCHEMAS[question]
    req = VLMRequest(
        role="physics",
        system=SYSTEM_PROMPT,
        text=QUESTIONS[question].format(obj=f"'{query.name}'"),
        images=(image,) if image is not None else (),
        schema=schema,
        context={
            "question": question,
            "object_name": query.name,
            "object_kind": query.kind,
            "instruction": instruction,
        },
    )
    if vlm is None:
        return fallback_answer(req, schema), "offline"
    try:
        reply = vlm.complete(req)
    except VLMError as exc:
        return fallback_answer(req, schema), f"offline-fallback: backend failed ({exc})"
    if isinstance(reply.parsed, schema):
        return reply.parsed, "vlm"
    try:
        return schema.model_validate_json(reply.text), "vlm"
    except (ValidationError, ValueError) as exc:
        why = str(exc).splitlines()[0]
        return fallback_answer(req, schema), f"offline-fallback: reply not usable ({why})"


def fallback_answer(request: VLMRequest, schema: type[BaseModel]) -> BaseModel:
    """The default backend's (the offline stand-in's) answer to ``request``: what perception uses without a VLM
    or when a VLM's reply cannot be used. Resolved through the backend registry, so perception imports no backend."""
    from simpact.vlm.registry import default_backend

    reply = default_backend().complete(request)
    return reply.parsed if isinstance(reply.parsed, schema) else schema.model_validate_json(reply.text)


def physical_parameters(
    query: ObjectQuery, vlm: VLMBackend | None = None, image: np.ndarray | None = None, instruction: str = ""
) -> ObjectPhysics:
    """Q2 for a rigid object; Q3 then Q4 or Q5 for a deformable one. Clamped into the valid ranges."""
    clamps: list[Clamp] = []
    sources: list[tuple[str, str]] = []

    def q(question: Question) -> Any:  # the answer model of that question (Q2-Q5)
        ans, src = ask(question, query, vlm, image, instruction)
        sources.append((question, src))
        return _clamp(ans, query.name, question, clamps)

    if query.kind == "rigid":
        a = q("Q2")
        return ObjectPhysics(
            query.name,
            "rigid",
            mass_kg=a.mass_kg,
            friction=a.friction,
            com_offset_m=tuple(a.com_offset_m),
            clamps=tuple(clamps),
            sources=tuple(sources),
        )
    solver = q("Q3").solver
    if solver == "pd":
        a = q("Q4")
        mat = Material(
            model="rope",
            youngs_modulus_pa=a.youngs_modulus_pa,
            poisson_ratio=a.poisson_ratio,
            density_kg_m3=a.density_kg_m3,
            friction=a.friction,
        )
    else:
        a = q("Q5")
        mat = Material(
            model=a.material,
            youngs_modulus_pa=a.youngs_modulus_pa,
            poisson_ratio=a.poisson_ratio,
            density_kg_m3=a.density_kg_m3,
            friction_angle_deg=a.friction_angle_deg,
            yield_stress_pa=a.yield_stress_pa,
            friction=a.friction,
        )
    return ObjectPhysics(
        query.name, "deformable", solver=solver, material=mat, clamps=tuple(clamps), sources=tuple(sources)
    )


def physical_parameters_many(
    queries: Sequence[ObjectQuery],
    vlm: VLMBackend | None = None,
    image: np.ndarray | None = None,
    instruction: str = "",
    max_workers: int = 8,
) -> dict[str, ObjectPhysics]:
    """:func:`physical_parameters` for every distinct query (by name), concurrently; keyed by the query's name."""
    unique = list({q.name: q for q in queries}.values())
    if len(unique) <= 1 or max_workers <= 1:
        return {q.name: physical_parameters(q, vlm, image, instruction) for q in unique}
    with ThreadPoolExecutor(max_workers=min(max_workers, len(unique)), thread_name_prefix="simpact-physics") as pool:
        futures = {q.name: pool.submit(physical_parameters, q, vlm, image, instruction) for q in unique}
    return {name: f.result() for name, f in futures.items()}
