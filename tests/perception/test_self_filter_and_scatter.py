"""The tabletop segmenter ignores the robot's own gripper and gathers scattered bits of one colour (strewn beans)."""

from __future__ import annotations

import numpy as np
from synthetic import Prim, render

from simpact.core.types import GripperState, Pose
from simpact.perception.segment import (
    SegmenterConfig,
    colour_distance,
    find_clusters,
    rgb_to_lab,
    robot_points,
)


def _with_gripper(obs, position, width=0.0, tool="paddle"):
    g = GripperState(pose=Pose(position=position, quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=width, tool=tool)
    return type(obs)(rgb=obs.rgb, depth_m=obs.depth_m, camera=obs.camera, instruction=obs.instruction, gripper=g)


def test_robot_points_cover_the_jaws_and_the_palm_but_not_the_table_beside_them():
    g = GripperState(pose=Pose(position=(0.5, 0.0, 0.05), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=0.0, tool="paddle")
    pts = np.array([[0.5, 0.0, 0.05], [0.5, 0.0, 0.12], [0.5, 0.0, 0.4], [0.5, 0.2, 0.05], [0.5, 0.0, 0.035]])
    # the TCP between the jaws, the palm, the wrist column above it, 20 cm beside, 1.5 cm below the TCP
    # (the paddle reaches 1 cm below it: 5 mm beyond its tips, inside the 1 cm margin, outside a zero one)
    np.testing.assert_array_equal(robot_points(pts, g, 0.01), [True, True, True, False, True])
    np.testing.assert_array_equal(robot_points(pts, g, 0.0), [True, True, True, False, False])


def test_a_dark_gripper_above_the_table_is_not_a_scene_object():
    """A dark plate hanging at the gripper's proprioceptive pose is found only with the self-filter off."""
    jaw = Prim("box", (0.08, 0.02, 0.06), (0.5, 0.0), rgb=(0.1, 0.1, 0.1), z_m=0.08)
    obs = _with_gripper(render([jaw]), (0.5, 0.0, 0.06))
    on = find_clusters(obs, SegmenterConfig())
    off = find_clusters(obs, SegmenterConfig(self_filter_margin_m=None))
    assert len(off.clusters) == 1 and len(on.clusters) == 0


def test_scattered_bits_of_one_colour_form_one_cluster():
    """Nine 9 mm brown cubes 4 cm apart are each too small to be an object; together they are one scatter."""
    bits = [
        Prim("box", (0.009, 0.009, 0.009), (0.46 + 0.04 * i, -0.04 + 0.04 * j), rgb=(0.35, 0.2, 0.1))
        for i in range(3)
        for j in range(3)
    ]
    red = Prim("box", (0.05, 0.05, 0.05), (0.5, 0.15), rgb=(0.8, 0.1, 0.1))
    obs = render([*bits, red])
    brown = rgb_to_lab(np.array([0.35, 0.2, 0.1]))

    def brown_clusters(cfg):
        return [c for c in find_clusters(obs, cfg).clusters if colour_distance(c.lab, brown) < 15]

    (scatter,) = brown_clusters(SegmenterConfig())
    xy = scatter.points_world[:, :2]
    assert xy[:, 0].max() - xy[:, 0].min() > 0.07 and xy[:, 1].max() - xy[:, 1].min() > 0.07  # spans all nine
    assert brown_clusters(SegmenterConfig(min_fragment_voxels=12)) == []  # without fragments they are lost


def _cluster(index, lab, height, rect, base=0.0, n=200, scatter=False):
    from simpact.perception.segment import Cluster

    pts = np.zeros((n, 3))
    return Cluster(
        index=index,
        points_world=pts,
        pixel_index=np.arange(n),
        lab=np.asarray(lab, float),
        height_m=height,
        footprint_area_m2=rect[0] * rect[1],
        rect_size_m=rect,
        base_m=base,
        scatter=scatter,
    )


def test_a_missing_pile_is_reported_missing_not_matched_to_an_upright_object_of_a_similar_colour():
    """After a sweep the beans hide in the box: a grey 8.5 cm block is not "coffee beans"; a low brown pile is."""
    from simpact.perception.objects import ObjectQuery
    from simpact.perception.segment import assign, name_colour, named_colour_distance

    beans = ObjectQuery(name="coffee beans", kind="deformable")
    grey_block = _cluster(0, (60.0, 2.0, -5.0), 0.085, (0.064, 0.057))
    far_colour = _cluster(1, (97.0, -21.0, 89.0), 0.02, (0.06, 0.05))  # a flat lime thing: colour far off
    assert named_colour_distance(name_colour("coffee beans"), grey_block.lab) < 45  # only the shape rules it out
    out, _ = assign([beans], [grey_block, far_colour])
    assert "coffee beans" not in out
    pile = _cluster(2, (23.0, 13.0, 21.0), 0.011, (0.057, 0.045))
    out, _ = assign([beans], [grey_block, far_colour, pile])
    assert out["coffee beans"] == (2,)


def test_a_rigid_object_is_never_a_scatter_of_fragments_even_of_a_closer_colour():
    """A few stray red fragments match "red" better than the shaded red box; the box is still the box."""
    from simpact.perception.objects import ObjectQuery
    from simpact.perception.segment import assign

    box = ObjectQuery(name="red pocky box", kind="rigid", shape="box")
    whole = _cluster(0, (54.0, 78.0, 59.0), 0.028, (0.15, 0.04), n=5900)
    bits = _cluster(1, (53.0, 67.0, 46.0), 0.026, (0.01, 0.005), n=5, scatter=True)
    out, _ = assign([box], [bits, whole])
    assert out["red pocky box"] == (0,)
