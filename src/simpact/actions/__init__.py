"""The symbolic action space, its JSON parser and the Action2Pose mapping to waypoints."""

from simpact.actions.action2pose import MotionLimits, action_to_waypoints
from simpact.actions.parse import extract_json, parse_action, parse_proposals, parse_sequence
from simpact.actions.primitives import (
    Action,
    ActionProposal,
    Descend,
    Grasp,
    GripperControl,
    Lift,
    Move,
    MoveDelta,
    ProposalSet,
    Push,
    Release,
    Rotate,
)

__all__ = [
    "Action",
    "ActionProposal",
    "Descend",
    "Grasp",
    "GripperControl",
    "Lift",
    "MotionLimits",
    "Move",
    "MoveDelta",
    "ProposalSet",
    "Push",
    "Release",
    "Rotate",
    "action_to_waypoints",
    "extract_json",
    "parse_action",
    "parse_proposals",
    "parse_sequence",
]
