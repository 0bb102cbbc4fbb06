"""The offline stand-in's answers to the physics questions: Q1 from the instruction's words, Q2-Q5 from a table.

Q1: every "<the|a> [modifiers] <known noun>" phrase becomes an object, the first one is manipulated, the others
take their role from the preposition before them ("into" -> support, "around" -> obstacle, ...); a plural
reference ("the others", "the other cartons") becomes one group entry (``plural=True``) whose members perception
finds by shape and size. Q2-Q5: a table of common household materials (first match wins), generic defaults
otherwise. Not a VLM: it never looks at the image.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from typing import Any

from simpact.offline import grammar


@dataclass(frozen=True)
class _Query:
    name: str
    kind: str
    shape: str | None = None
    role: str = "manipulated"
    plural: bool = False
    similar_to: str | None = None
    max_members: int = 6

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# noun (regex) -> (kind, shape hint). Longer phrases first so "coffee beans" wins over "beans".
_NOUNS: list[tuple[str, str, str | None]] = [
    (r"coffee beans", "deformable", None),
    (r"play-?doh", "deformable", None),
    (r"dough|clay|plasticine", "deformable", None),
    (r"beans|rice|sand|grains", "deformable", None),
    (r"rope|cable|string|cord", "deformable", None),
    (r"sponge|jelly|towel|cloth", "deformable", None),
    (r"carton", "rigid", "box"),
    (r"box|block|cube|book", "rigid", "box"),
    (r"bowl", "rigid", "bowl"),
    (r"bin|tray|basket", "rigid", "open_box"),
    (r"bottle|can|cup|mug|cylinder|jar|puck|disc|disk", "rigid", "cylinder"),
    (r"wall|barrier|peg", "rigid", "box"),
    (r"ball|sphere|apple", "rigid", "sphere"),  # not "orange": a colour word
    # kitchen and grocery items (LIBERO's among them): what a model would guess from the word alone
    (r"ramekin", "rigid", "bowl"),
    (r"plate|dish|saucer", "rigid", "cylinder"),
    (r"soup|sauce|ketchup|dressing|pot|kettle", "rigid", "cylinder"),
    (r"cheese|butter|pudding|juice|milk|caddy", "rigid", "box"),
]
_NOUN_RE = re.compile(
    r"\b(?:the|a|an)\s+((?:[a-z][\w'-]*\s+){0,3}?)(" + "|".join(n for n, _, _ in _NOUNS) + r")\b", re.IGNORECASE
)
_ROLE_BY_PREPOSITION: dict[str, str] = {
    "into": "support",
    "in": "support",
    "onto": "support",
    "on": "support",
    "against": "support",
    "around": "obstacle",
    "past": "obstacle",
    "avoiding": "obstacle",
    "behind": "obstacle",
    "with": "reference",
    "to": "reference",
    "next": "reference",
    "beside": "reference",
}
# "the others", "the other cartons", "the rest of the boxes", "all other bowls"
_PLURAL_RE = re.compile(
    r"\b(?:the|all)\s+(?:other|remaining)(?:s\b|\s+(" + "|".join(n for n, _, _ in _NOUNS) + r")(?:e?s)\b)"
    r"|\bthe\s+rest(?:\s+of\s+the\s+(" + "|".join(n for n, _, _ in _NOUNS) + r")(?:e?s))?\b",
    re.IGNORECASE,
)
_COLOURS = {
    "white",
    "black",
    "grey",
    "gray",
    "red",
    "pink",
    "orange",
    "yellow",
    "green",
    "blue",
    "purple",
    "violet",
    "brown",
    "beige",
    "cyan",
}
_NOT_MODIFIERS = {"of", "and", "to", "at", "it", "its", "with", "into", "around", "free", "end", "edge"}


def objects_answer(instruction: str) -> list[dict[str, Any]]:
    """Q1: parse the task objects out of an instruction (see the module docstring), as the reply's object list."""
    found: list[_Query] = []
    seen: set[str] = set()
    for m in _NOUN_RE.finditer(instruction):
        raw = m.group(1).split()
        # "and" stays between two colour words ("the red and blue peg": one two-coloured object)
        words = [
            w
            for i, w in enumerate(raw)
            if w.lower() not in _NOT_MODIFIERS
            or (
                w.lower() == "and"
                and 0 < i < len(raw) - 1
                and raw[i - 1].lower() in _COLOURS
                and raw[i + 1].lower() in _COLOURS
            )
        ]
        noun = m.group(2)
        name = " ".join([*words, noun])
        key = name.lower()
        if key in seen:
            continue
        seen.add(key)
        kind, shape = next((k, s) for n, k, s in _NOUNS if re.fullmatch(n, noun, re.IGNORECASE))
        before = instruction[: m.start()].split()
        prep = before[-1].lower() if before else ""
        role: str = "manipulated" if not found else _ROLE_BY_PREPOSITION.get(prep, "reference")
        if shape == "box" and role == "support" and prep in ("into", "in"):
            shape = "open_box"
        found.append(_Query(name=name, kind=kind, shape=shape if kind == "rigid" else None, role=role))
    found = _with_grammar_phrases(found, instruction, seen)
    for m in _PLURAL_RE.finditer(instruction):
        noun = m.group(1) or m.group(2)
        like = found[0] if found else None
        if noun is not None:  # "the other cartons": like the first object of that noun, else its own class
            like = next((o for o in found if re.search(rf"\b{noun}$", o.name, re.IGNORECASE)), like)
        base = noun or (like.name.split()[-1] if like is not None else "object")
        kind, shape = next(
            ((k, s) for n, k, s in _NOUNS if re.fullmatch(n, base, re.IGNORECASE)),
            (like.kind, like.shape) if like is not None else ("rigid", None),
        )
        name = f"other {base}{'es' if re.search(r'(x|ch|sh|s)$', base) else 's'}"
        if name.lower() in seen or like is None:
            continue
        seen.add(name.lower())
        found.append(
            _Query(
                name=name,
                kind=kind,
                shape=shape if kind == "rigid" else None,
                role="reference",
                plural=True,
                similar_to=like.name,
            )
        )
    if not found:
        # An instruction that names nothing we know: let segmentation pick the most salient object.
        found.append(_Query(name="object", kind="rigid", shape=None))
    return [q.as_dict() for q in found[:8]]


def _with_grammar_phrases(found: list[_Query], instruction: str, seen: set[str]) -> list[_Query]:
    """The objects a generic instruction's grammar names that no known noun caught ("the alphabet soup"): added
    as rigid objects of unknown shape (perception chooses it), with the grammar's object first, as manipulated."""
    g = grammar.parse(instruction)
    if g is None:
        return found
    phrases = [(g.object.head, "manipulated")]
    if g.support is not None:
        phrases.append((g.support.head, "support"))
    for p in (g.object, *([g.support] if g.support else [])):
        phrases.extend((r, "reference") for r in p.references)

    def covers(q: _Query, head: str) -> bool:
        return head.lower().split()[-1] in q.name.lower().split()

    out = list(found)
    for head, role in phrases:
        if not head or any(covers(q, head) for q in out) or head.lower() in seen:
            continue
        seen.add(head.lower())
        q = _Query(name=head, kind="rigid", shape=None, role=role)
        if role == "manipulated":  # the instruction's object leads; what was first becomes what its word says
            out = [q, *(_Query(**{**o.as_dict(), "role": _demoted(o, instruction)}) for o in out)]
        else:
            out.append(q)
    return out


def _demoted(q: _Query, instruction: str) -> str:
    """The role of an object that is not the manipulated one, from the preposition before its name."""
    if q.role != "manipulated":
        return q.role
    before = instruction.lower().split(q.name.lower())[0].split()
    before = [w for w in before if w not in ("the", "a", "an")]
    return _ROLE_BY_PREPOSITION.get(before[-1] if before else "", "reference")


# Q2-Q5 answers: (name pattern, rigid Q2, deformable (Q3 solver, Q4/Q5 answer)). First match wins, so the
# specific entries come before the generic ones.
_RIGID_TABLE: list[tuple[str, dict[str, Any]]] = [
    (r"pocky", dict(mass_kg=0.07, friction=0.4)),
    (r"clamp|vise|vice|weight|anvil", dict(mass_kg=1.5, friction=0.6)),  # holders are heavy, metal
    (r"carton", dict(mass_kg=0.2, friction=0.45)),
    (r"bowl", dict(mass_kg=0.15, friction=0.45)),
    (r"bottle", dict(mass_kg=0.3, friction=0.4)),
    (r"can\b|cup|mug|jar", dict(mass_kg=0.25, friction=0.45)),
    (r"brown box|cardboard", dict(mass_kg=0.35, friction=0.55)),
    (r"box|block|cube|book", dict(mass_kg=0.25, friction=0.5)),
    (r"ball|sphere|apple", dict(mass_kg=0.15, friction=0.6)),
]
_RIGID_DEFAULT = dict(mass_kg=0.2, friction=0.5)
_PD_TABLE: list[tuple[str, dict[str, Any]]] = [
    (r"rope|cable|string|cord", dict(youngs_modulus_pa=1e6, poisson_ratio=0.3, density_kg_m3=1100.0, friction=0.5)),
]
_MPM_TABLE: list[tuple[str, dict[str, Any]]] = [
    (
        r"play-?doh|dough|clay|plasticine",
        dict(
            material="plasticine",
            youngs_modulus_pa=2e5,
            poisson_ratio=0.4,
            density_kg_m3=1500.0,
            yield_stress_pa=3e3,
            friction=0.5,
        ),
    ),
    (
        r"bean|rice|sand|grain|sugar|salt",
        dict(
            material="sand",
            youngs_modulus_pa=3e5,
            poisson_ratio=0.3,
            density_kg_m3=650.0,
            friction_angle_deg=30.0,
            friction=0.5,
        ),
    ),
    (
        r"foam|sponge",
        dict(material="foam", youngs_modulus_pa=5e4, poisson_ratio=0.2, density_kg_m3=100.0, friction=0.5),
    ),
    (
        r"metal|wire|foil",
        dict(
            material="metal",
            youngs_modulus_pa=1e9,
            poisson_ratio=0.3,
            density_kg_m3=2700.0,
            yield_stress_pa=1e6,
            friction=0.5,
        ),
    ),
]
_MPM_DEFAULT = dict(material="jelly", youngs_modulus_pa=1e5, poisson_ratio=0.35, density_kg_m3=1000.0, friction=0.5)
_PD_DEFAULT = _PD_TABLE[0][1]


def _lookup(table, name: str, default):
    return next((ans for pat, ans in table if re.search(pat, name, re.IGNORECASE)), default)


def physics_answer(question: str, object_name: str) -> dict[str, Any]:
    """The answer to ``question`` (Q2 to Q5) for ``object_name``, from the table of common materials."""
    if question == "Q2":
        return dict(_lookup(_RIGID_TABLE, object_name, _RIGID_DEFAULT))
    if question == "Q3":
        pd_match = any(re.search(p, object_name, re.IGNORECASE) for p, _ in _PD_TABLE)
        return {"solver": "pd" if pd_match else "mpm"}
    if question == "Q4":
        return dict(_lookup(_PD_TABLE, object_name, _PD_DEFAULT))
    if question == "Q5":
        return dict(_lookup(_MPM_TABLE, object_name, _MPM_DEFAULT))
    raise ValueError(f"unknown question {question!r}; valid: Q2, Q3, Q4, Q5 (Q1 is objects_answer)")
