"""Q1: which objects the instruction needs, rigid or deformable, and their role in the task.

The VLM names the objects (``ObjectsAnswer``, the strict reply schema). Without a VLM the request goes to the
default backend (the offline stand-in, ``simpact.offline.answers``), which parses the instruction.

A plural reference ("the others", "the other cartons") becomes one GROUP query (``plural=True``) whose
members are every remaining object of the same shape and size class as the object named in ``similar_to``
(the manipulated one by default); each member is its own scene object (``other_carton_0``, ...).
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field

from simpact.core.types import Frozen

ShapeHint = Literal["box", "open_box", "cylinder", "sphere", "bowl", "mesh"]
Role = Literal["manipulated", "support", "obstacle", "reference"]


class ObjectQuery(Frozen):
    """One task object as the VLM names it ("pink bowl"), with the simulator class and a shape hint."""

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


class ObjectsAnswer(Frozen):
    """The strict reply schema of Q1."""

    objects: list[ObjectQuery] = Field(min_length=1, max_length=8)
