"""Wire schemas: the JSON the VLM must return for each role, as pydantic models.

The models validate leniently (unused numeric fields may be omitted or null; unknown keys are ignored), while
:func:`strict_json_schema` turns them into the strict form that OpenAI's ``json_schema`` structured output,
Gemini's ``response_json_schema`` and Anthropic's tool ``input_schema`` accept: every property required,
``additionalProperties: false``, unused fields nullable, no ``$ref`` (definitions are inlined), exclusive
bounds relaxed to inclusive ones (validation still applies the strict bound).
Units: metres, radians, kilograms, pascals, kg/m^3, degrees where the field name says so.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from functools import lru_cache
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from simpact.actions.action2pose import MotionLimits, action_to_waypoints
from simpact.actions.parse import parse_proposals
from simpact.actions.primitives import OPTIMIZER_TYPES, SAMPLING_TYPES, ProposalSet
from simpact.core.types import GRIPPER_MAX_WIDTH_M, GripperState, WorkspaceLimits
from simpact.errors import ActionError, ActionParseError

Number = float | None


class _Wire(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")


# ---- action roles ---------------------------------------------------------------------------------------------
class SampleActionWire(_Wire):
    """One sampling primitive; fields a primitive does not use are null."""

    type: Literal["PUSH", "LIFT", "DESCEND", "GRASP", "RELEASE", "ROTATE", "MOVE"]
    delta_x: Number = Field(None, description="metres, world frame (PUSH, MOVE)")
    delta_y: Number = Field(None, description="metres, world frame (PUSH, MOVE)")
    delta_z: Number = Field(None, description="metres (LIFT and DESCEND: magnitude; MOVE: signed)")
    delta_yaw: Number = Field(None, description="radians about the world z axis (ROTATE)")
    width: Number = Field(None, ge=0.0, le=GRIPPER_MAX_WIDTH_M, description="metres, 0.0 closed, 0.1 open (GRASP)")
    reasoning: str = ""


class SampleProposalWire(_Wire):
    description: str = ""
    action_sequence: list[SampleActionWire] = Field(min_length=1)


class SampleProposalSetWire(_Wire):
    """The sampling role's answer (prompt l_sample)."""

    action_proposals: list[SampleProposalWire] = Field(min_length=1)


class OptimizeActionWire(_Wire):
    """One optimizer action: a 6-D end-effector delta (``move``) or a gripper width (``gripper_control``)."""

    type: Literal["move", "gripper_control"]
    delta_x: Number = Field(None, description="metres, world frame (move)")
    delta_y: Number = Field(None, description="metres, world frame (move)")
    delta_z: Number = Field(None, description="metres, world frame (move)")
    delta_roll: Number = Field(None, description="radians, world frame (move)")
    delta_pitch: Number = Field(None, description="radians, world frame (move)")
    delta_yaw: Number = Field(None, description="radians, world frame (move)")
    width: Number = Field(None, ge=0.0, le=GRIPPER_MAX_WIDTH_M, description="metres (gripper_control)")
    reasoning: str = ""


class OptimizeProposalWire(_Wire):
    description: str = ""
    action_sequence: list[OptimizeActionWire] = Field(min_length=1)


class OptimizeProposalSetWire(_Wire):
    """The optimizer role's answer (prompt l_opt): exactly one proposal is asked for."""

    action_proposals: list[OptimizeProposalWire] = Field(min_length=1)


# ---- judging and selection ------------------------------------------------------------------------------------
class JudgeWire(_Wire):
    """Success evaluation of one rollout. ``score`` in [0, 1] ranks failed rollouts for the optimizer."""

    reasoning: str = ""  # first, so that a model answering in schema order reasons before it decides
    success: bool
    score: float = Field(0.0, ge=0.0, le=1.0)


class SelectWire(_Wire):
    """The best rollout (0-based index into the group shown) for the no_optimizer ablation and CEM."""

    reasoning: str = ""
    best_index: int = Field(ge=0)


class VerifyWire(_Wire):
    """Proposer-verifier ablation: the VLM's own prediction, without simulation, that a proposal succeeds."""

    reasoning: str = ""  # first, so that a model answering in schema order reasons before it decides
    success: bool
    score: float = Field(0.0, ge=0.0, le=1.0)


# ---- physical-parameter questions (supplementary Q1-Q5) -------------------------------------------------------
class ObjectWire(_Wire):
    name: str = Field(min_length=1, description="snake_case, e.g. brown_box")
    simulator: Literal["rigid", "deformable"]
    shape: Literal["box", "cylinder", "bowl", "sphere", "other"]
    colors: list[str] = Field(default_factory=list, description="colour words, e.g. ['brown']")


class ObjectsWire(_Wire):
    """Q1: the objects to manipulate and whether each needs a rigid or a deformable simulator."""

    objects: list[ObjectWire] = Field(min_length=1)
    reasoning: str = ""


class RigidParamsWire(_Wire):
    """Q2: mass and (Coulomb) friction coefficient of a rigid object."""

    mass_kg: float = Field(gt=0.0, le=100.0)
    friction: float = Field(ge=0.0, le=3.0)
    reasoning: str = ""


class DeformableSolverWire(_Wire):
    """Q3: projective dynamics (stiff, elastic: ropes, cloth) or the material point method (soft, plastic)."""

    solver: Literal["pd", "mpm"]
    reasoning: str = ""


class PDParamsWire(_Wire):
    """Q4: elastic parameters for projective dynamics."""

    youngs_modulus_pa: float = Field(gt=0.0)
    poisson_ratio: float = Field(ge=0.0, le=0.499)
    density_kg_m3: float = Field(gt=0.0)
    reasoning: str = ""


class MPMParamsWire(_Wire):
    """Q5: material class and constitutive parameters for the material point method."""

    material: Literal["jelly", "metal", "sand", "foam", "plasticine"]
    youngs_modulus_pa: float = Field(gt=0.0)
    poisson_ratio: float = Field(ge=0.0, le=0.499)
    density_kg_m3: float = Field(gt=0.0)
    friction_angle_deg: float | None = Field(None, ge=0.0, le=90.0, description="sand only")
    yield_stress_pa: float | None = Field(None, gt=0.0, description="plastic materials only")
    reasoning: str = ""


ROLE_SCHEMAS: dict[str, type[BaseModel]] = {
    "sample": SampleProposalSetWire,
    "optimize": OptimizeProposalSetWire,
    "judge": JudgeWire,
    "select": SelectWire,
    "verify": VerifyWire,
    "objects": ObjectsWire,
}
PHYSICS_SCHEMAS: dict[str, type[BaseModel]] = {
    "q1": ObjectsWire,
    "q2": RigidParamsWire,
    "q3": DeformableSolverWire,
    "q4": PDParamsWire,
    "q5": MPMParamsWire,
}


# ---- strict JSON schema ---------------------------------------------------------------------------------------
def _inline(node: Any, defs: dict[str, Any]) -> Any:
    if isinstance(node, dict):
        if "$ref" in node:
            target = defs[node["$ref"].rsplit("/", 1)[-1]]
            extra = {k: v for k, v in node.items() if k != "$ref"}
            return _inline({**copy.deepcopy(target), **extra}, defs)
        out = {k: _inline(v, defs) for k, v in node.items() if k not in ("$defs", "title", "default")}
        # Gemini's Schema has no exclusive bounds: send inclusive ones (the pydantic model still enforces gt/lt).
        for excl, incl in (("exclusiveMinimum", "minimum"), ("exclusiveMaximum", "maximum")):
            if excl in out:
                out[incl] = out.pop(excl)
        if out.get("type") == "object" and "properties" in out:
            out["required"] = list(out["properties"])
            out["additionalProperties"] = False
        return out
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


@lru_cache(maxsize=64)
def _strict_cached(schema: type[BaseModel]) -> str:
    raw = schema.model_json_schema()
    return json.dumps(_inline(raw, raw.get("$defs", {})))  # property order kept: models answer in it


def strict_json_schema(schema: type[BaseModel]) -> dict[str, Any]:
    """The strict, ``$ref``-free JSON Schema of ``schema`` (a fresh dict each call)."""
    return json.loads(_strict_cached(schema))


def schema_json(schema: type[BaseModel] | None) -> str:
    """Canonical text of the strict schema ('' for None): what caches and transcripts hash."""
    return "" if schema is None else _strict_cached(schema)


# ---- converters -----------------------------------------------------------------------------------------------
def drop_nulls(obj: Any) -> Any:
    """``obj`` without null fields: wire schemas send every field, nullable where a primitive does not use it."""
    if isinstance(obj, dict):
        return {k: drop_nulls(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [drop_nulls(v) for v in obj]
    return obj


def to_proposal_set(wire: BaseModel | dict | str) -> ProposalSet:
    """A sampling or optimizer answer (wire model, dict or JSON text) as a ``ProposalSet``.

    Null fields are dropped so that each primitive keeps only its own parameters; everything else is
    ``simpact.actions.parse.parse_proposals``'s job (it raises ``ActionParseError``).
    """
    data: Any = wire.model_dump() if isinstance(wire, BaseModel) else wire
    if isinstance(data, str):
        return parse_proposals(data)
    return parse_proposals(drop_nulls(data))


def action_validator(
    role: Literal["sample", "optimize"],
    *,
    start: GripperState | None = None,
    workspace: WorkspaceLimits | None = None,
    limits: MotionLimits | None = None,
    expected_count: int | None = None,
) -> Callable[[BaseModel], None]:
    """A ``validate`` hook for :func:`simpact.vlm.policy.complete_validated` on a proposal answer.

    It raises ``ActionError`` (shown to the model in the repair prompt) when a proposal uses a primitive of
    the other role, has a non-finite or out-of-range value, has the wrong count, or - given ``start`` and
    ``workspace`` - would take the gripper outside the workspace.
    """
    allowed = SAMPLING_TYPES if role == "sample" else OPTIMIZER_TYPES

    def check(parsed: BaseModel) -> None:
        ps = to_proposal_set(parsed)
        if expected_count is not None and len(ps.action_proposals) != expected_count:
            raise ActionError(
                f"expected exactly {expected_count} entries in 'action_proposals', got {len(ps.action_proposals)}"
            )
        for i, prop in enumerate(ps.action_proposals):
            for j, a in enumerate(prop.action_sequence):
                if a.type not in allowed:
                    raise ActionParseError(
                        f"proposal {i} action {j}: type {a.type!r} is not allowed here; use one of {list(allowed)}",
                        raw=a.model_dump(),
                        index=j,
                    )
                for k, v in a.params().items():
                    if isinstance(v, float) and not math.isfinite(v):
                        raise ActionParseError(f"proposal {i} action {j}: {k} is not finite", raw=a.model_dump())
            if start is not None and workspace is not None:
                try:
                    action_to_waypoints(
                        prop.action_sequence, start, workspace=workspace, limits=limits or MotionLimits()
                    )
                except ActionError as exc:
                    raise type(exc)(f"proposal {i}: {exc}", raw=exc.raw, index=exc.index) from exc

    return check


def select_validator(group_size: int) -> Callable[[BaseModel], None]:
    """A ``validate`` hook for a ``SelectWire`` answer: ``best_index`` must be in [0, group_size)."""

    def check(parsed: BaseModel) -> None:
        idx = getattr(parsed, "best_index", None)
        if not isinstance(idx, int) or not 0 <= idx < group_size:
            raise ActionError(f"best_index must be an integer in [0, {group_size - 1}], got {idx!r}")

    return check
