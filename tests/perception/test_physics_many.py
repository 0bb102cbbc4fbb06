"""Physical parameters of several objects: each distinct question once (a plural group shares one), the
objects' questions concurrently, each deformable's Q3 -> Q4/Q5 chain in order."""

from __future__ import annotations

import json
import threading

from simpact.perception.objects import ObjectQuery
from simpact.perception.physics import physical_parameters_many
from simpact.vlm.protocol import VLMReply


class _Together:
    """Answers Q2 only once two Q2 calls are in flight (a barrier), and Q3/Q4 at once; records every request."""

    name, model = "fake", "fake-1"

    def __init__(self):
        self.requests = []
        self._lock = threading.Lock()
        self._q2 = threading.Barrier(2, timeout=20)

    def complete(self, request):
        with self._lock:
            self.requests.append(request)
        q = request.context["question"]
        if q == "Q2":
            self._q2.wait()
            return VLMReply(text=json.dumps({"mass_kg": 0.3, "friction": 0.4}))
        if q == "Q3":
            return VLMReply(text=json.dumps({"solver": "pd"}))
        return VLMReply(text=json.dumps({"youngs_modulus_pa": 1e6, "poisson_ratio": 0.3, "density_kg_m3": 900.0}))


def test_a_plural_group_is_asked_once_and_different_objects_together():
    """The white carton, the 'other cartons' group listed for each of its three members and a rope: one Q2 per
    distinct query (two, answered only when both are in flight), the rope's Q3 before its Q4."""
    carton = ObjectQuery(name="white carton", kind="rigid", shape="box")
    group = ObjectQuery(name="other cartons", kind="rigid", shape="box", role="reference", plural=True)
    rope = ObjectQuery(name="rope", kind="deformable")
    be = _Together()
    out = physical_parameters_many([carton, group, group, group, rope], be, instruction="align them")
    assert set(out) == {"white carton", "other cartons", "rope"}
    asked = [(q.context["question"], q.context["object_name"]) for q in be.requests]
    assert sorted(asked) == sorted([("Q2", "white carton"), ("Q2", "other cartons"), ("Q3", "rope"), ("Q4", "rope")])
    assert asked.index(("Q3", "rope")) < asked.index(("Q4", "rope"))
    assert out["other cartons"].mass_kg == 0.3 and out["rope"].material.youngs_modulus_pa == 1e6
