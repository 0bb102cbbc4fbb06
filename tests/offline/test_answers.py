"""Q1 through the offline backend keeps everything the offline parser knows (plural reference groups too)."""

from simpact.offline.answers import objects_answer
from simpact.perception.objects import ObjectQuery, ObjectsAnswer
from simpact.vlm import get
from simpact.vlm.protocol import VLMRequest


def test_q1_through_the_offline_backend_matches_the_offline_parser_including_groups():
    """'align with the others' yields the white carton plus a plural group, asked directly or through the backend."""
    instr = "Push the white carton forward to align horizontally with the others."
    reply = get("offline").complete(
        VLMRequest(role="objects", system="", text=instr, schema=ObjectsAnswer, context={"instruction": instr})
    )
    assert reply.parsed == ObjectsAnswer(objects=[ObjectQuery(**q) for q in objects_answer(instr)])
    assert any(q.plural for q in reply.parsed.objects)


def test_a_two_coloured_object_keeps_both_colours_and_a_bin_is_a_container():
    from simpact.offline.answers import objects_answer

    peg = objects_answer("Lift the red and blue peg (24 cm long) and stand it upright on the table.")
    assert [o["name"] for o in peg] == ["red and blue peg"] and peg[0]["shape"] == "box"
    tray = objects_answer("Put the cup on the green tray.")
    assert [(o["name"], o["shape"], o["role"]) for o in tray] == [
        ("cup", "cylinder", "manipulated"),
        ("green tray", "open_box", "support"),
    ]
