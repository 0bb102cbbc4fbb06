"""Q1 through the offline backend keeps everything the offline parser knows (plural reference groups too)."""

from simpact.offline.answers import objects_answer
from simpact.perception.objects import ObjectQuery, ObjectsAnswer
from simpact.vlm import get
from simpact.vlm.protocol import VLMRequest


def test_q1_through_the_offline_backend_matches_the_offline_parser_including_groups():
    """'align with the others' yields the white carton plus a plural group, whether asked directly or via the backend."""
    instr = "Push the white carton forward to align horizontally with the others."
    reply = get("offline").complete(VLMRequest(role="objects", system="", text=instr, schema=ObjectsAnswer,
                                               context={"instruction": instr}))
    assert reply.parsed == ObjectsAnswer(objects=[ObjectQuery(**q) for q in objects_answer(instr)])
    assert any(q.plural for q in reply.parsed.objects)
