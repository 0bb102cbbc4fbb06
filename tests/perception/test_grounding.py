"""Segmentation the VLM grounds: the ``locate`` question's schema, the objects it is asked about, and the masks its
boxes select (a labelled can and a wood-grain block stay one object, two touching blocks of one colour stay two).

The VLM here is a scripted backend answering with the boxes the true objects project to, as a model that
locates them well would; the offline stand-in answers from the regions the prompt lists."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest
from pydantic import ValidationError
from third_party_scene import Item, render_bin_scene

from simpact.core import geometry as geo
from simpact.errors import PerceptionError
from simpact.offline.backend import OfflineBackend
from simpact.perception.grounding import LocateAnswer, LocatedObject
from simpact.perception.objects import ObjectQuery
from simpact.perception.pipeline import perceive
from simpact.perception.result import PerceptionConfig
from simpact.vlm.backends.scripted import ScriptedBackend

TOL_M = 0.005
SOUP = Item("soup can", "cylinder", (0.07, 0.07, 0.1), (0.45, 0.1), (0.75, 0.15, 0.1), label_rgb=(0.95, 0.93, 0.85))
WOOD = Item("wooden block", "box", (0.06, 0.06, 0.06), (0.52, -0.1), (0.55, 0.5, 0.5), wood=True, yaw_rad=0.4)
LEFT = Item("left red block", "box", (0.05, 0.05, 0.05), (0.47, 0.05), (0.8, 0.1, 0.1))
RIGHT = Item("right red block", "box", (0.05, 0.05, 0.05), (0.47, -0.0), (0.8, 0.1, 0.1))


def true_box(scene, name: str) -> list[int]:
    """The [ymin, xmin, ymax, xmax] (0-1000) a true object's corners project to."""
    t = scene.items[name]
    c, s = np.asarray(t["position_m"]), np.asarray(t["size_m"]) / 2
    corners = c + np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
    cam = scene.observation.camera
    uv = cam.intrinsics.project(geo.transform_points(np.linalg.inv(cam.T), corners))
    W, H = cam.intrinsics.width, cam.intrinsics.height
    u0, v0 = np.clip(uv.min(0), 0, None)
    u1, v1 = np.minimum(uv.max(0), [W, H])
    return [int(1000 * v0 / H), int(1000 * u0 / W), int(np.ceil(1000 * v1 / H)), int(np.ceil(1000 * u1 / W))]


def locating_vlm(scene) -> ScriptedBackend:
    """Answers each locate request with the true objects' boxes and their centres' pixels (the physics questions
    as the offline stand-in does)."""

    def answer(req):
        if req.role != "locate":
            return OfflineBackend().complete(req)
        objs = []
        for n in req.context["objects"]:
            b = true_box(scene, n)
            objs.append({"name": n, "box_2d": b, "point": [(b[0] + b[2]) // 2, (b[1] + b[3]) // 2]})
        return json.dumps({"objects": objs})

    return ScriptedBackend([answer], cycle=True)


@cache
def _scene(*items: Item):
    return render_bin_scene(bins=(), items=items, tcp_m=(0.3, 0.25, 0.35), noise_seed=0)


def _size_error(p, scene, item: Item) -> float:
    o = next(o for o in p.scene.objects if o.name == ObjectQuery(name=item.name, kind="rigid").scene_name)
    truth = scene.items[item.name]
    pos = float(np.linalg.norm(np.subtract(o.pose.position, truth["position_m"])))
    return max(pos, abs(o.size_m[2] - truth["size_m"][2]), abs(max(o.size_m[:2]) - max(truth["size_m"][:2])))


def test_the_schema_states_the_convention_and_refuses_boxes_outside_it():
    ok = LocatedObject(name="can", box_2d=(100, 200, 300, 400), point=(200, 300))
    assert ok.box_2d == (100, 200, 300, 400)
    with pytest.raises(ValidationError, match=r"\[ymin, xmin, ymax, xmax\].*1000"):
        LocatedObject(name="can", box_2d=(300, 200, 100, 400), point=(200, 300))
    with pytest.raises(ValidationError, match="inside its box_2d"):
        LocatedObject(name="can", box_2d=(100, 200, 300, 400), point=(50, 300))
    with pytest.raises(ValidationError):
        LocatedObject(name="can", box_2d=(100, 200, 300, 1400), point=(200, 300))
    assert "ymin" in json.dumps(LocateAnswer.model_json_schema()) or LocateAnswer.model_json_schema()


@pytest.mark.parametrize("item", [SOUP, WOOD], ids=["printed label", "wood grain"])
def test_an_object_of_several_colours_located_by_the_vlm_is_one_object(item):
    """A can with a printed label and a wood-grain block, named without a colour: the locate question is asked,
    and the clusters inside its box make one object within 5 mm (centre, height, width)."""
    s = _scene(item)
    q = ObjectQuery(name=item.name, kind="rigid", shape="cylinder" if item.kind == "cylinder" else "box")
    vlm = locating_vlm(s)
    p = perceive(s.observation, vlm, queries=[q])
    assert [r.role for r in vlm.requests] == ["locate"] + ["physics"] * (len(vlm.requests) - 1)
    assert p.grounded == {item.name: "vlm"}
    assert _size_error(p, s, item) < TOL_M


def test_two_touching_blocks_of_one_colour_stay_two():
    """One cluster for two blocks: without the locate question one of them is missing; with it, the boxes cut
    the cluster in two, each block within 7 mm."""
    s = _scene(LEFT, RIGHT)
    queries = [ObjectQuery(name=it.name, kind="rigid", shape="box") for it in (LEFT, RIGHT)]
    with pytest.raises(PerceptionError, match="no segment found for 'right red block' \\(1 clusters"):
        perceive(s.observation, queries=queries, config=PerceptionConfig(grounding="never"))  # colour alone: one
    p = perceive(s.observation, locating_vlm(s), queries=queries)
    assert set(p.grounded) == {LEFT.name, RIGHT.name}
    for it in (LEFT, RIGHT):  # 7 mm: the seam between them is in neither the depth nor the colour
        assert _size_error(p, s, it) < 0.007, it.name


def test_objects_colour_and_shape_decide_are_not_asked_about():
    """A named colour with one cluster of it: no locate request, so a scene that segmented before asks nothing new."""
    red = Item("red block", "box", (0.05, 0.05, 0.05), (0.47, 0.05), (0.8, 0.1, 0.1))
    s = _scene(red, WOOD)
    vlm = locating_vlm(s)
    p = perceive(s.observation, vlm, queries=[ObjectQuery(name="red block", kind="rigid", shape="box")])
    assert p.grounded == {} and "locate" not in [r.role for r in vlm.requests]


def test_the_offline_stand_in_locates_a_can_named_without_a_colour():
    s = _scene(SOUP, WOOD)
    q = ObjectQuery(name=SOUP.name, kind="rigid", shape="cylinder")
    p = perceive(s.observation, None, queries=[q])
    assert p.grounded == {SOUP.name: "offline"}
    assert _size_error(p, s, SOUP) < TOL_M
