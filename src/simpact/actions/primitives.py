"""The paper's symbolic action space.

Sampling primitives (supplementary "Symbolic Actions"), all deltas in the world frame, metres and radians:
    PUSH(delta_x, delta_y)           horizontal move at the current height
    LIFT(delta_z)                    up by |delta_z|
    DESCEND(delta_z)                 down by |delta_z|
    GRASP(width)                     set the gripper width (0.0 closed, 0.1 fully open)
    RELEASE                          open fully
    ROTATE(delta_yaw)                yaw about the world z axis
    MOVE(delta_x, delta_y, delta_z)  free translation
The optimizer's format (prompt l_opt):
    move(delta_x, delta_y, delta_z, delta_roll, delta_pitch, delta_yaw)
    gripper_control(width)
Every action may carry a free-text ``reasoning``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from simpact.core.types import GRIPPER_MAX_WIDTH_M, Finite

Width = Annotated[float, Field(ge=0.0, le=GRIPPER_MAX_WIDTH_M, description="metres; 0.0 closed, 0.1 fully open")]


class _Action(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")
    reasoning: str = ""

    def params(self) -> dict:
        return self.model_dump(exclude={"type", "reasoning"})

    def __str__(self) -> str:
        args = ", ".join(f"{k}={v:+.3f}" for k, v in self.params().items())
        return f"{self.type}({args})"  # type: ignore[attr-defined]


class Push(_Action):
    type: Literal["PUSH"] = "PUSH"
    delta_x: Finite = 0.0
    delta_y: Finite = 0.0


class Lift(_Action):
    type: Literal["LIFT"] = "LIFT"
    delta_z: Finite


class Descend(_Action):
    type: Literal["DESCEND"] = "DESCEND"
    delta_z: Finite


class Grasp(_Action):
    type: Literal["GRASP"] = "GRASP"
    width: Width


class Release(_Action):
    type: Literal["RELEASE"] = "RELEASE"


class Rotate(_Action):
    type: Literal["ROTATE"] = "ROTATE"
    delta_yaw: Finite


class Move(_Action):
    type: Literal["MOVE"] = "MOVE"
    delta_x: Finite = 0.0
    delta_y: Finite = 0.0
    delta_z: Finite = 0.0


class MoveDelta(_Action):
    """The optimizer's 6-D end-effector delta: translation in metres, then a world-frame roll/pitch/yaw."""

    type: Literal["move"] = "move"
    delta_x: Finite = 0.0
    delta_y: Finite = 0.0
    delta_z: Finite = 0.0
    delta_roll: Finite = 0.0
    delta_pitch: Finite = 0.0
    delta_yaw: Finite = 0.0


class GripperControl(_Action):
    type: Literal["gripper_control"] = "gripper_control"
    width: Width


Action = Annotated[
    Push | Lift | Descend | Grasp | Release | Rotate | Move | MoveDelta | GripperControl, Field(discriminator="type")
]

ACTION_TYPES: dict[str, type[_Action]] = {
    cls.model_fields["type"].default: cls
    for cls in (Push, Lift, Descend, Grasp, Release, Rotate, Move, MoveDelta, GripperControl)
}
SAMPLING_TYPES = ("PUSH", "LIFT", "DESCEND", "GRASP", "RELEASE", "ROTATE", "MOVE")
OPTIMIZER_TYPES = ("move", "gripper_control")


class ActionProposal(BaseModel):
    """One plan: a description of its logic and the action sequence."""

    model_config = ConfigDict(frozen=True)
    description: str = ""
    action_sequence: tuple[Action, ...]

    def summary(self) -> str:
        return " -> ".join(str(a) for a in self.action_sequence)


class ProposalSet(BaseModel):
    """The VLM's answer: ``{"action_proposals": [{"description", "action_sequence"}, ...]}``."""

    model_config = ConfigDict(frozen=True)
    action_proposals: tuple[ActionProposal, ...]
