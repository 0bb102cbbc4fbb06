"""Q1: which objects the instruction needs, rigid or deformable, and their role in the task.

The VLM names the objects (``ObjectsAnswer``); offline, :func:`offline_objects_answer` parses the instruction:
every "<the|a> [modifiers] <known noun>" phrase becomes an object, the first one is manipulated, the others
take their role from the preposition before them ("into" -> support, "around" -> obstacle, ...).
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

ShapeHint = Literal["box", "open_box", "cylinder", "sphere", "bowl", "mesh"]
Role = Literal["manipulated", "support", "obstacle", "reference"]


class ObjectQuery(BaseModel):
    """One task object as the VLM names it ("pink bowl"), with the simulator class and a shape hint."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=60)
    kind: Literal["rigid", "deformable"]
    shape: ShapeHint | None = None  # rigid only; None lets reconstruction fall back to a completed hull
    role: Role = "manipulated"

    @property
    def scene_name(self) -> str:
        """The name as a SceneSpec identifier: lower case, words joined by underscores."""
        s = re.sub(r"[^a-z0-9\-]+", "_", self.name.lower()).strip("_")
        return s or "object"


class ObjectsAnswer(BaseModel):
    """The strict reply schema of Q1."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    objects: list[ObjectQuery] = Field(min_length=1, max_length=8)


# noun (regex) -> (kind, shape hint). Longer phrases first so "coffee beans" wins over "beans".
_NOUNS: list[tuple[str, str, ShapeHint | None]] = [
    (r"coffee beans", "deformable", None),
    (r"play-?doh", "deformable", None),
    (r"dough|clay|plasticine", "deformable", None),
    (r"beans|rice|sand|grains", "deformable", None),
    (r"rope|cable|string|cord", "deformable", None),
    (r"sponge|jelly|towel|cloth", "deformable", None),
    (r"carton", "rigid", "box"),
    (r"box|block|cube|book", "rigid", "box"),
    (r"bowl", "rigid", "bowl"),
    (r"bottle|can|cup|mug|cylinder|jar", "rigid", "cylinder"),
    (r"ball|sphere|apple", "rigid", "sphere"),  # not "orange": a colour word
]
_NOUN_RE = re.compile(
    r"\b(?:the|a|an)\s+((?:[a-z][\w'-]*\s+){0,2}?)(" + "|".join(n for n, _, _ in _NOUNS) + r")\b", re.IGNORECASE
)
_ROLE_BY_PREPOSITION: dict[str, Role] = {
    "into": "support", "in": "support", "onto": "support", "on": "support", "against": "support",
    "around": "obstacle", "past": "obstacle", "avoiding": "obstacle", "behind": "obstacle",
    "with": "reference", "to": "reference", "next": "reference", "beside": "reference",
}
_NOT_MODIFIERS = {"of", "and", "to", "at", "it", "its", "with", "into", "around", "free", "end", "edge"}


def offline_objects_answer(instruction: str) -> ObjectsAnswer:
    """Parse the task objects out of an instruction without a VLM (see the module docstring)."""
    found: list[ObjectQuery] = []
    seen: set[str] = set()
    for m in _NOUN_RE.finditer(instruction):
        words = [w for w in m.group(1).split() if w.lower() not in _NOT_MODIFIERS]
        noun = m.group(2)
        name = " ".join([*words, noun])
        key = name.lower()
        if key in seen:
            continue
        seen.add(key)
        kind, shape = next((k, s) for n, k, s in _NOUNS if re.fullmatch(n, noun, re.IGNORECASE))
        before = instruction[: m.start()].split()
        prep = before[-1].lower() if before else ""
        role: Role = "manipulated" if not found else _ROLE_BY_PREPOSITION.get(prep, "reference")
        if shape == "box" and role == "support" and prep in ("into", "in"):
            shape = "open_box"
        found.append(ObjectQuery(name=name, kind=kind, shape=shape if kind == "rigid" else None, role=role))
    if not found:
        # An instruction that names nothing we know: let segmentation pick the most salient object.
        found.append(ObjectQuery(name="object", kind="rigid", shape=None))
    return ObjectsAnswer(objects=found[:8])
