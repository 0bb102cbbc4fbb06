"""The offline stand-in's generic grammar, on the benchmarks' own sentences (docs/offline_backend.md lists them)."""

from __future__ import annotations

import pytest

from simpact.errors import SimpactError
from simpact.offline.answers import objects_answer
from simpact.offline.grammar import DEFAULT_LIFT_M, parse
from simpact.offline.strategies import match_task

# (instruction, form, object head, support head, offset (forward, left) m, height m, tolerance m)
CASES = [
    # the example world
    ("Push the red box forward by about 10 cm without toppling it.", "push", "red box", None, (0.10, 0.0), None, None),
    # Meta-World (worlds/bridge/metaworld/world.py words the goal)
    (
        "Push the red puck 25 cm forward and 6 cm to the left of where it is now, to within 5 cm.",
        "push",
        "red puck",
        None,
        (0.25, 0.06),
        None,
        0.05,
    ),
    (
        "Push the red puck 26 cm forward and 6 cm to the right of where it is now, to within 5 cm. A wall stands "
        "on the table; the puck must not be lifted.",
        "push",
        "red puck",
        None,
        (0.26, -0.06),
        None,
        0.05,
    ),
    (
        "Pick up the red puck and hold it 19 cm forward and 8 cm to the right of where it is now and 29 cm above "
        "the table, to within 7 cm.",
        "pick",
        "red puck",
        None,
        (0.19, -0.08),
        0.29,
        0.07,
    ),
    # ManiSkill (worlds/bridge/maniskill/world.py)
    (
        "Push the blue cube 20 cm forward of where it is now, to within 10 cm; keep it on the table.",
        "push",
        "blue cube",
        None,
        (0.20, 0.0),
        None,
        0.10,
    ),
    (
        "Pull the blue cube 20 cm backward of where it is now, to within 10 cm.",
        "pull",
        "blue cube",
        None,
        (-0.2, 0.0),
        None,
        0.1,
    ),
    (
        "Pick up the red cube and hold it still 3 cm forward and 6 cm to the right of where it is now, with its "
        "centre 29 cm above the table, to within 2.5 cm.",
        "pick",
        "red cube",
        None,
        (0.03, -0.06),
        0.29,
        0.025,
    ),
    (
        "Pick up the red cube and hold it still 0 cm of where it is now, with its centre 20 cm above the table, "
        "to within 2.5 cm.",
        "pick",
        "red cube",
        None,
        (0.0, 0.0),
        0.20,
        0.025,
    ),
    (
        "Stack the red cube on the green cube and let go of it, so that it rests there on its own.",
        "stack",
        "red cube",
        "green cube",
        None,
        None,
        None,
    ),
    (
        "Lift the red and blue peg (24 cm long, lying on the table) and stand it upright on one end on the table.",
        "upright",
        "red and blue peg",
        None,
        None,
        None,
        None,
    ),
    # LIBERO's phrasings (its world comes later; the grammar reads them already)
    ("pick up the alphabet soup and place it in the basket", "place", "alphabet soup", "basket", None, None, None),
    (
        "pick up the black bowl between the plate and the ramekin and place it on the plate",
        "place",
        "black bowl",
        "plate",
        None,
        None,
        None,
    ),
    ("put the bowl on the stove", "place", "bowl", "stove", None, None, None),
    ("put the cream cheese in the bowl", "place", "cream cheese", "bowl", None, None, None),
    ("put the black bowl on top of the cabinet", "place", "black bowl", "cabinet", None, None, None),
    # users' words
    ("push the mug 5 cm to the left", "push", "mug", None, (0.0, 0.05), None, None),
    ("Pull the box back by 8 cm.", "pull", "box", None, (-0.08, 0.0), None, None),
    ("Pick up the can", "pick", "can", None, None, None, None),
    ("lift the can by 5 cm", "pick", "can", None, None, None, None),
]


@pytest.mark.parametrize("text, form, obj, support, offset, height, tol", CASES)
def test_the_benchmarks_sentences_parse_into_their_goal(text, form, obj, support, offset, height, tol):
    """Each benchmark's instruction gives its form, its object (and support), the table-frame offset (+x forward,
    +y left), the height above the table and the stated tolerance."""
    g = parse(text)
    assert g is not None and g.form == form and g.object.head == obj
    assert (g.support.head if g.support else None) == support
    if offset is None:
        assert g.offset_m is None
    else:
        assert g.offset_m == pytest.approx(offset)
    assert g.height_m == (pytest.approx(height) if height is not None else None)
    assert g.tolerance_m == (pytest.approx(tol) if tol is not None else None)


def test_a_bare_pick_lifts_ten_centimetres_and_a_stated_lift_is_kept():
    """ "Pick up the can" lifts by the default 10 cm; "lift the can by 5 cm" by 5."""
    assert parse("Pick up the can").lift_m == pytest.approx(DEFAULT_LIFT_M)
    assert parse("lift the can by 5 cm").lift_m == pytest.approx(0.05)


def test_constraints_and_approximations_are_read():
    """ "about" marks the distance approximate; "without toppling", "keep it on the table" and "must not be
    lifted" become constraints; "24 cm long" a stated length."""
    g = parse("Push the red box forward by about 10 cm without toppling it.")
    assert g.approximate and g.keep_upright and not g.keep_on_table
    assert parse(
        "Push the blue cube 20 cm forward of where it is now, to within 10 cm; keep it on the table."
    ).keep_on_table
    assert parse("Lift the red and blue peg (24 cm long, lying on the table) and stand it upright.").length_m == 0.24


def test_a_qualifier_names_the_references_that_pick_one_of_several():
    """ "the black bowl between the plate and the ramekin": head "black bowl", qualifier "between" its two
    references."""
    o = parse("pick up the black bowl between the plate and the ramekin and place it on the plate").object
    assert (o.head, o.qualifier, o.references) == ("black bowl", "between", ("plate", "ramekin"))


@pytest.mark.parametrize(
    "text",
    [
        "open the top drawer of the cabinet",
        "Sweep the grey block across the table into the square hole in the table.",
        "Grab the free end of the rope and arrange the rope to a U shape.",
        "Fold the towel in half.",
        "Pull the drawer",
    ],
)
def test_sentences_outside_the_grammar_are_not_read(text):
    """Opening, sweeping, folding, a task swallowed into an object phrase: no goal."""
    assert parse(text) is None


def test_lab_instructions_keep_their_own_strategies():
    """The seven lab sentences match the lab strategies, which come first (a generic form never takes them)."""
    lab = {
        "Push the white carton forward to align horizontally with the others.": "non_toppling_push",
        "Grasp the pink bowl at its edge and stack it with the blue bowl.": "bowl_stacking",
        "Make the red pocky box lean vertically against the brown box.": "pivoting",
        "Grab the free end of the rope and arrange the rope to a U shape.": "shape_rope",
        "Squeeze the Play-Doh to a square shape with equal sides.": "shape_dough",
        "Push the orange bottle around the box to the image's bottom-right.": "avoid_obstacle",
        "Sweep the coffee beans into the purple box.": "sweeping",
    }
    for text, name in lab.items():
        assert match_task(text).name == name


def test_the_refusal_names_the_generic_forms():
    """An instruction outside the grammar is refused, naming the lab tasks and every generic form."""
    with pytest.raises(SimpactError) as e:
        match_task("open the top drawer of the cabinet")
    for word in ("non_toppling_push", "push", "pull", "pick up", "place", "stack", "upright", "--vlm gemini"):
        assert word in str(e.value)


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            "pick up the alphabet soup and place it in the basket",
            [("alphabet soup", "manipulated", "cylinder"), ("basket", "support", "open_box")],
        ),
        (
            "put the cream cheese in the bowl",
            [("cream cheese", "manipulated", "box"), ("bowl", "support", "bowl")],
        ),
        ("put the bowl on the stove", [("bowl", "manipulated", "bowl"), ("stove", "support", None)]),
    ],
)
def test_q1_names_every_object_the_grammar_reads_with_the_instructions_object_first(text, expected):
    """Q1 from words it has no noun for: the grammar's object is the manipulated one and leads the list, a noun the
    stand-in does not know is a rigid object whose shape perception chooses."""
    got = [(o["name"], o["role"], o["shape"]) for o in objects_answer(text)]
    assert got[: len(expected)] == expected
