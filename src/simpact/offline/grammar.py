"""The generic instruction grammar of the offline stand-in: push, pull, pick up, put or place, stack, lift upright.

:func:`parse` reads an instruction into a frozen :class:`Goal` (which form, which object, where to), or returns
None for a sentence outside the grammar. Distances are the instruction's own words, read in the robot's frame,
which is the table frame of the scene context (+x forward, +y left): "25 cm forward and 6 cm to the left of where
it is now" is the table-frame offset (0.25, 0.06) m. Nothing else is read: no goal that the sentence does not
state, no world's internals. The forms and their phrasings are documented in docs/offline_backend.md, with the
benchmarks' sentences as test cases (tests/offline/test_grammar.py).

Object phrases are free text ("the alphabet soup", "the black bowl between the plate and the ramekin"): a
phrase splits into its head ("black bowl") and an optional spatial qualifier ("between", ["plate",
"ramekin"]) that picks one of several look-alike objects; names are resolved against the scene context later.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

Form = Literal["push", "pull", "pick", "place", "stack", "upright"]

# What the refusal names: one line per form, in the words a user writes.
FORMS: tuple[tuple[Form, str], ...] = (
    ("push", "push X forward|back|left|right [by N cm] | N cm forward and M cm to the left of where it is now"),
    ("pull", "pull X back|... [by N cm] (as push: the gripper reaches past X and draws it)"),
    ("pick", "pick up X [and hold|lift it N cm above the table | ... of where it is now, to within T cm]"),
    ("place", "put|place X in|on Y, or pick up X and put|place it in|on Y"),
    ("stack", "stack X on Y [and let go of it]"),
    ("upright", "lift|stand X upright (on one end on the table)"),
)

_NUM = r"(\d+(?:\.\d+)?)"
_UNIT = r"(cm|mm|m)\b"
_ABOUT = r"(?:(?:about|around|roughly|approximately|some)\s+)?"
_SCALE = {"cm": 0.01, "mm": 0.001, "m": 1.0}
# A direction word and its table-frame unit vector (x forward, y left).
_DIRECTIONS: dict[str, tuple[float, float]] = {
    "forward": (1.0, 0.0),
    "forwards": (1.0, 0.0),
    "ahead": (1.0, 0.0),
    "away": (1.0, 0.0),
    "backward": (-1.0, 0.0),
    "backwards": (-1.0, 0.0),
    "back": (-1.0, 0.0),
    "closer": (-1.0, 0.0),
    "left": (0.0, 1.0),
    "right": (0.0, -1.0),
}
_DIR = r"(forwards?|ahead|away|backwards?|back|closer|left|right)"
# "25 cm forward", "6 cm to the left", "forward by about 10 cm", "to the left", "back"
_OFFSET_RE = re.compile(
    rf"(?:{_ABOUT}{_NUM}\s*{_UNIT}\s+)?(?:to\s+the\s+|towards?\s+the\s+)?{_DIR}\b(?:\s+by\s+{_ABOUT}{_NUM}\s*{_UNIT})?",
    re.I,
)
_ZERO_OFFSET_RE = re.compile(r"\b0\s*cm\s+of\s+where\b", re.I)
_HEIGHT_RE = re.compile(rf"{_ABOUT}{_NUM}\s*{_UNIT}\s+(?:above|over|off)\s+the\s+(?:table|surface|ground)", re.I)
_LIFT_BY_RE = re.compile(
    rf"\b(?:lift|raise|hold)\s+it\s+(?:up\s+)?(?:by\s+)?{_ABOUT}{_NUM}\s*{_UNIT}(?!\s+(?:above|over|off)\b)"
    rf"|\b{_ABOUT}{_NUM}\s*{_UNIT}\s+(?:up|higher)\b",
    re.I,
)
_TOLERANCE_RE = re.compile(rf"\bwithin\s+{_ABOUT}{_NUM}\s*{_UNIT}", re.I)
_KEEP_ON_TABLE_RE = re.compile(r"keep (?:it )?on the table|must not be lifted|without lifting|not lift", re.I)
_UPRIGHT_KEEP_RE = re.compile(r"without (?:toppling|tipping|knocking)|keep(?:ing)? it upright", re.I)

_ART = r"(?:(?:the|a|an)\s+)?"
# The end of an object phrase: punctuation, a parenthesis, or "and" followed by the next verb.
_NEXT_VERB = (
    r"hold|lift|raise|place|put|set|stand|keep|let|move|bring|then|carry|drop|release|leave|push|pull|stack|turn"
)
_END_X = rf"(?=\s*(?:\(|,|\.|;|:|!|$)|\s+and\s+(?:{_NEXT_VERB})\b|\s+up\b|\s+(?:by\s+)?{_ABOUT}{_NUM}\s*{_UNIT})"
_END_Y = r"(?=\s*(?:\(|,|\.|;|:|!|$)|\s+(?:and|so|without|then|to\s+within|until|while)\b)"
_ON = r"(?:on\s+top\s+of|onto|on|atop|over)"
_IN = r"(?:into|inside|in)"

_UPRIGHT_RE = re.compile(
    rf"^\s*(?:lift|stand|set|place|put|turn|raise|get|pick\s+up)\s+(?:up\s+)?{_ART}(?P<x>.+?){_END_X}"
    rf".*\b(?:upright|stand\w*\s+(?:it\s+)?up|on\s+(?:one|its)\s+end)\b",
    re.I | re.S,
)
_UPRIGHT_SIMPLE_RE = re.compile(
    rf"^\s*(?:stand|set|put|place|turn|lift)\s+{_ART}(?P<x>.+?)\s+(?:upright|up\s+on\s+(?:one|its)\s+end)\b", re.I
)
_STACK_RE = re.compile(rf"^\s*stack\s+{_ART}(?P<x>.+?)\s+(?P<rel>{_ON})\s+{_ART}(?P<y>.+?){_END_Y}", re.I | re.S)
_PLACE_RE = re.compile(
    rf"^\s*(?:put|place|set|drop|move)\s+{_ART}(?P<x>.+?)\s+(?P<rel>{_IN}|{_ON})\s+{_ART}(?P<y>.+?){_END_Y}",
    re.I | re.S,
)
_PICK_PLACE_RE = re.compile(
    rf"^\s*(?:pick\s+up|pick|grasp|grab|take)\s+(?:up\s+)?{_ART}(?P<x>.+?)\s+and\s+(?:then\s+)?"
    rf"(?:put|place|set|drop|move)\s+it\s+(?P<rel>{_IN}|{_ON})\s+{_ART}(?P<y>.+?){_END_Y}",
    re.I | re.S,
)
_PICK_RE = re.compile(
    rf"^\s*(?P<verb>pick\s+up|pick|grasp|grab|take|lift|raise)\s+(?:up\s+)?{_ART}(?P<x>.+?){_END_X}", re.I | re.S
)
_PUSH_RE = re.compile(
    rf"^\s*(?P<verb>push|pull|slide|drag|shove|nudge|move)\s+{_ART}(?P<x>.+?)"
    rf"(?=\s+(?:{_ABOUT}{_NUM}\s*{_UNIT}|(?:to\s+the\s+|towards?\s+the\s+)?{_DIR}\b|by\b))",
    re.I | re.S,
)
# What may follow a pick's object: nothing, "up", a height or lift, or "and" one of the verbs of holding it.
_PICK_REST_RE = re.compile(
    rf"^\s*(?:up\b)?\s*(?:$|[.,;:!(]|(?:by\s+)?{_ABOUT}{_NUM}\s*{_UNIT}|"
    r"and\s+(?:then\s+)?(?:hold|lift|raise|keep|carry|move|bring)\b)",
    re.I,
)
# An object phrase that swallowed another task ("the free end of the rope and arrange the rope ...").
_OTHER_TASK_RE = re.compile(r"\band\s+\w+\s+(?:the|it|a|an|them)\b", re.I)
# Spatial qualifiers inside an object phrase ("the black bowl between the plate and the ramekin").
_QUALIFIER_RE = re.compile(
    r"\s+(?P<prep>between|next\s+to|beside|near|in\s+front\s+of|behind|to\s+the\s+(?:left|right)\s+of|"
    r"on\s+top\s+of|on|in|inside|at|from)\s+(?P<rest>.+)$",
    re.I,
)


@dataclass(frozen=True)
class ObjectPhrase:
    """An object as the instruction names it: its head ("black bowl") and an optional spatial qualifier."""

    text: str
    head: str
    qualifier: str | None = None  # "between", "next to", "on", ...
    references: tuple[str, ...] = ()  # the qualifier's objects ("plate", "ramekin")


@dataclass(frozen=True)
class Goal:
    """What a generic instruction asks for, in the table frame (metres; +x forward, +y left)."""

    form: Form
    text: str
    object: ObjectPhrase
    support: ObjectPhrase | None = None  # place, stack: where it goes
    relation: Literal["in", "on"] | None = None
    offset_m: tuple[float, float] | None = None  # from where the object is now
    height_m: float | None = None  # the object's centre above the table
    lift_m: float | None = None  # above where it is now
    tolerance_m: float | None = None  # as stated ("to within N cm")
    approximate: bool = False  # "about", "roughly"
    keep_on_table: bool = False  # "keep it on the table", "must not be lifted"
    keep_upright: bool = False  # "without toppling it"
    length_m: float | None = None  # a stated length ("24 cm long")
    notes: tuple[str, ...] = field(default_factory=tuple)


def _metres(num: str, unit: str) -> float:
    return float(num) * _SCALE[unit.lower()]


def _clean(phrase: str) -> str:
    p = re.sub(r"\s+", " ", phrase).strip(" ,.;:")
    p = re.sub(r"^(?:the|a|an)\s+", "", p, flags=re.I)
    return p


def object_phrase(text: str) -> ObjectPhrase:
    """Split a free-text object phrase into its head and its spatial qualifier (if any)."""
    t = _clean(re.sub(r"\([^)]*\)", " ", text))
    m = _QUALIFIER_RE.search(t)
    if m is None or not m.start():
        return ObjectPhrase(text=t, head=t)
    refs = tuple(_clean(r) for r in re.split(r"\s+and\s+", m.group("rest")) if _clean(r))
    return ObjectPhrase(
        text=t, head=_clean(t[: m.start()]), qualifier=re.sub(r"\s+", " ", m.group("prep").lower()), references=refs
    )


def _offset(clause: str) -> tuple[tuple[float, float] | None, bool]:
    """The table-frame offset a clause states (None if it states no direction), and whether it is approximate."""
    if _ZERO_OFFSET_RE.search(clause):
        return (0.0, 0.0), False
    fwd = left = 0.0
    found, approx = False, bool(re.search(r"\b(?:about|around|roughly|approximately|some)\b", clause, re.I))
    for m in _OFFSET_RE.finditer(clause):
        n, u, word, n2, u2 = m.groups()
        d = _DIRECTIONS[word.lower()]
        dist = _metres(n, u) if n is not None else (_metres(n2, u2) if n2 is not None else None)
        if dist is None:
            dist, approx = DEFAULT_PUSH_M, True
        fwd += d[0] * dist
        left += d[1] * dist
        found = True
    return ((fwd, left) if found else None), approx


# A bare direction ("push it forward") moves it this far (an assumption, stated in the plan's description).
DEFAULT_PUSH_M = 0.10
DEFAULT_LIFT_M = 0.10


def _common(text: str) -> dict:
    tol = _TOLERANCE_RE.search(text)
    length = re.search(rf"{_NUM}\s*{_UNIT}\s+long", text, re.I)
    return {
        "tolerance_m": _metres(tol.group(1), tol.group(2)) if tol else None,
        "keep_on_table": bool(_KEEP_ON_TABLE_RE.search(text)),
        "keep_upright": bool(_UPRIGHT_KEEP_RE.search(text)),
        "length_m": _metres(length.group(1), length.group(2)) if length else None,
    }


def _relation(word: str) -> Literal["in", "on"]:
    return "in" if re.fullmatch(_IN, word.strip(), re.I) else "on"


@lru_cache(maxsize=256)
def parse(instruction: str) -> Goal | None:
    """The instruction as a :class:`Goal`, or None when it is outside the grammar (see :data:`FORMS`)."""
    text = re.sub(r"\s+", " ", instruction or "").strip()
    if not text:
        return None
    first = re.split(r"(?<=[.;!])\s+", text)[0]  # the first sentence is the task; later ones add constraints
    common = _common(text)
    m = _UPRIGHT_RE.search(first) or _UPRIGHT_SIMPLE_RE.search(first)
    if m:
        return Goal(form="upright", text=text, object=object_phrase(m.group("x")), **common)
    for rx, form in ((_STACK_RE, "stack"), (_PICK_PLACE_RE, "place"), (_PLACE_RE, "place")):
        m = rx.search(first)
        if m:
            rel = _relation(m.group("rel"))
            return Goal(
                form=form,  # type: ignore[arg-type]
                text=text,
                object=object_phrase(m.group("x")),
                support=object_phrase(m.group("y")),
                relation=rel,
                **common,
            )
    m = _PICK_RE.search(first)
    if m and _PICK_REST_RE.match(first[m.end() :]) and not _OTHER_TASK_RE.search(object_phrase(m.group("x")).head):
        rest = first[m.end() :]
        offset, approx = _offset(re.sub(_HEIGHT_RE, " ", rest))
        h = _HEIGHT_RE.search(rest)
        by = re.match(rf"\s+(?:up\s+)?(?:by\s+)?{_ABOUT}{_NUM}\s*{_UNIT}", rest)
        lift = _LIFT_BY_RE.search(rest)
        lift_m = None
        if h is None and (lift is not None or by is not None) and offset is None:
            g = [x for x in (by or lift).groups() if x is not None]  # type: ignore[union-attr]
            lift_m = _metres(g[0], g[1])
        elif h is None:
            lift_m = DEFAULT_LIFT_M
        return Goal(
            form="pick",
            text=text,
            object=object_phrase(m.group("x")),
            offset_m=offset,
            height_m=_metres(h.group(1), h.group(2)) if h else None,
            lift_m=lift_m,
            approximate=approx,
            **common,
        )
    m = _PUSH_RE.search(first)
    if m:
        offset, approx = _offset(first[m.end() :])
        if offset is not None:
            verb = m.group("verb").lower()
            return Goal(
                form="pull" if verb in ("pull", "drag") else "push",
                text=text,
                object=object_phrase(m.group("x")),
                offset_m=offset,
                approximate=approx,
                **common,
            )
    return None


def forms_text() -> str:
    """The generic forms, for an error message."""
    return "; ".join(f"{name}: {words}" for name, words in FORMS)
