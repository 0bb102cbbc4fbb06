"""Q1: which objects the instruction needs, rigid or deformable, and their role in the task.

The VLM names the objects (``ObjectsAnswer``); offline, :func:`offline_objects_answer` parses the instruction:
every "<the|a> [modifiers] <known noun>" phrase becomes an object, the first one is manipulated, the others
take their role from the preposition before them ("into" -> support, "around" -> obstacle, ...).

A plural reference ("the others", "the other cartons") becomes one GROUP query (``plural=True``) whose
members are every remaining object of the same shape and size class as the object named in ``similar_to``
(the manipulated one by default); each member is its own scene object (``other_carton_0``, ...).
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
    # A plural group ("the other cartons"): every unclaimed object shaped and sized like ``similar_to``.
    plural: bool = False
    similar_to: str | None = Field(None, max_length=60)  # another query's name; None: the manipulated object
    max_members: int = Field(6, ge=1, le=12)

    @property
    def scene_name(self) -> str:
        """The name as a SceneSpec identifier: lower case, words joined by underscores."""
        s = re.sub(r"[^a-z0-9\-]+", "_", self.name.lower()).strip("_")
        return s or "object"

    def member_name(self, i: int) -> str:
        """Scene name of the i-th member of a plural group: "other cartons" -> "other_carton_0"."""
        words = self.scene_name.split("_")
        words[-1] = singular(words[-1])
        return "_".join(words) + f"_{i}"


def singular(noun: str) -> str:
    """English singular of a plural object noun (cartons -> carton, boxes -> box, others -> other)."""
    n = noun.lower()
    if re.search(r"(x|ch|sh|ss)es$", n):
        return noun[:-2]
    if n.endswith("ies") and len(n) > 4:
        return noun[:-3] + "y"
    if n.endswith("s") and not n.endswith("ss"):
        return noun[:-1]
    return noun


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
# "the others", "the other cartons", "the rest of the boxes", "all other bowls"
_PLURAL_RE = re.compile(
    r"\b(?:the|all)\s+(?:other|remaining)(?:s\b|\s+(" + "|".join(n for n, _, _ in _NOUNS) + r")(?:e?s)\b)"
    r"|\bthe\s+rest(?:\s+of\s+the\s+(" + "|".join(n for n, _, _ in _NOUNS) + r")(?:e?s))?\b",
    re.IGNORECASE,
)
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
    for m in _PLURAL_RE.finditer(instruction):
        noun = m.group(1) or m.group(2)
        like = found[0] if found else None
        if noun is not None:  # "the other cartons": like the first object of that noun, else its own class
            like = next((o for o in found if re.search(rf"\b{noun}$", o.name, re.IGNORECASE)), like)
        base = noun or (like.name.split()[-1] if like is not None else "object")
        kind, shape = next(((k, s) for n, k, s in _NOUNS if re.fullmatch(n, base, re.IGNORECASE)),
                           (like.kind, like.shape) if like is not None else ("rigid", None))
        name = f"other {base}{'es' if re.search(r'(x|ch|sh|s)$', base) else 's'}"
        if name.lower() in seen or like is None:
            continue
        seen.add(name.lower())
        found.append(ObjectQuery(name=name, kind=kind, shape=shape if kind == "rigid" else None, role="reference",
                                 plural=True, similar_to=like.name))
    if not found:
        # An instruction that names nothing we know: let segmentation pick the most salient object.
        found.append(ObjectQuery(name="object", kind="rigid", shape=None))
    return ObjectsAnswer(objects=found[:8])
