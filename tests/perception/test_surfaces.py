"""The support under the objects, not the largest plane: bins on stands with the room's floor in view, a shelf
above a table, a workspace that reaches no surface, and two surfaces the geometry cannot tell apart."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest
from third_party_scene import CAN_D_M, CAN_H_M, BinSpec, Item, ShelfSpec, render_bin_scene, tripod_camera

from simpact.core.observation import Observation
from simpact.core.types import GripperState, Pose, WorkspaceLimits
from simpact.errors import ObservationError
from simpact.perception import surfaces
from simpact.perception.frame import estimate_table_frame
from simpact.perception.objects import ObjectQuery
from simpact.perception.pipeline import perceive
from simpact.perception.segment import fit_table_plane
from simpact.vlm.backends.scripted import ScriptedBackend

TOL_M = 0.005
STAND_M = 0.8
SODA_CAN = ObjectQuery(name="red soda can", kind="rigid", shape="cylinder")


@cache
def _stand_scene(workspace: WorkspaceLimits | None = None):
    bins = (
        BinSpec("blue bin", (0.47, 0.12), 0.02, (0.2, 0.35, 0.75)),
        BinSpec("green bin", (0.47, -0.13), 0.02, (0.2, 0.6, 0.3)),
    )
    items = (
        Item("red can", "cylinder", (CAN_D_M, CAN_D_M, CAN_H_M), (0.475, 0.115), (0.8, 0.08, 0.08), in_bin="blue bin"),
        Item("yellow block", "box", (0.05, 0.05, 0.05), (0.46, -0.125), (0.9, 0.75, 0.1), in_bin="green bin"),
    )
    return render_bin_scene(bins=bins, items=items, stand_m=STAND_M, workspace=workspace)


def _object(p, name):
    return next(o for o in p.scene.objects if o.name == name)


def test_bins_on_stands_with_the_floor_in_view_stand_on_their_floors_not_the_rooms():
    """The floor of the room, 80 cm below, is the largest plane; the workspace reaches the bins' floors, so the
    planning frame's z = 0 is their floor (within 2 mm) and the soda can stands on it, found within 5 mm."""
    s = _stand_scene()
    frame = estimate_table_frame(s.observation)
    assert abs(frame.T_world_table[2, 3] - 0.02) < 0.002, frame.T_world_table[:3, 3]
    p = perceive(s.observation, queries=[SODA_CAN])
    can = _object(p, "red_soda_can")
    pos_world = frame.point_to_world(np.asarray(can.pose.position))
    assert np.linalg.norm(pos_world - s.items["red can"]["position_m"]) < TOL_M, pos_world
    assert abs(can.size_m[2] - CAN_H_M) < TOL_M and abs(can.size_m[0] - CAN_D_M) < TOL_M, can.size_m
    assert not p.warnings, p.warnings


def test_a_workspace_that_reaches_no_surface_is_refused_with_the_surfaces_found_listed():
    s = _stand_scene(WorkspaceLimits(z=(0.3, 0.6)))
    with pytest.raises(ObservationError, match=r"no surface in view fits the workspace .*z = -0\.8\d\d m") as e:
        estimate_table_frame(s.observation)
    assert "lowest reach z = +0.300 m" in str(e.value) and "robot.json" in str(e.value)


def test_a_box_on_a_shelf_above_a_table_stands_on_the_shelf():
    """A shelf 16 cm above the table: the table stays the planning frame's z = 0, the red box on the shelf is found
    within 5 mm, its bottom on the shelf's board, and the shelf joins the scene as its support."""
    shelf = ShelfSpec((0.5, -0.05), (0.16, 0.36, 0.015), 0.16)
    box = Item("red box", "box", (0.05, 0.07, 0.09), (0.5, -0.02), (0.8, 0.1, 0.1), in_bin="shelf", yaw_rad=0.2)
    s = render_bin_scene(bins=(), items=(box,), shelf=shelf, tcp_m=(0.3, 0.1, 0.35))
    p = perceive(s.observation, queries=[ObjectQuery(name="red box", kind="rigid", shape="box")])
    got = _object(p, "red_box")
    assert np.linalg.norm(np.subtract(got.pose.position, s.items["red box"]["position_m"])) < TOL_M, got.pose
    assert abs(got.pose.position[2] - got.size_m[2] / 2 - shelf.top_m) < TOL_M
    assert sorted(got.size_m[:2]) == pytest.approx([0.05, 0.07], abs=TOL_M) and got.size_m[2] == pytest.approx(
        0.09, abs=TOL_M
    )
    support = _object(p, "support_of_red_box")
    assert support.pose.position[2] + support.size_m[2] / 2 == pytest.approx(shelf.top_m, abs=TOL_M)


def _grid(x0, x1, y0, y1, z, step=0.01):
    x, y = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


def _two_platforms() -> np.ndarray:
    """The floor at z = -0.8 m and two platforms, at 0 and 5 cm, each with a block standing on it."""
    return np.vstack(
        [
            _grid(-1.0, 1.5, -1.0, 1.0, -0.8, 0.02),
            _grid(0.3, 0.6, -0.35, -0.05, 0.0),
            _grid(0.3, 0.6, 0.05, 0.35, 0.05),
            _grid(0.4, 0.45, -0.25, -0.2, 0.04, 0.005),  # a block's top on the low platform
            _grid(0.4, 0.45, 0.2, 0.25, 0.09, 0.005),  # and on the high one
        ]
    )


def test_the_first_surface_found_is_the_dominant_plane_itself():
    P = _two_platforms()
    first = surfaces.find_surfaces(P)[0].plane
    plane, _ = fit_table_plane(P)
    assert np.array_equal(first.normal, plane.normal) and first.offset_m == plane.offset_m


def test_two_surfaces_the_workspace_reaches_alike_are_chosen_by_the_vlm_and_the_answer_is_checked():
    P = _two_platforms()
    found = surfaces.find_surfaces(P)
    heights = sorted(round(float(-s.plane.offset_m / -s.plane.normal[2]), 3) for s in found)
    assert {-0.8, 0.0, 0.05} <= set(heights)  # a block's top is a level surface too, out of reach here
    lo, hi = np.array([0.2, -0.4, 0.04]), np.array([0.7, 0.4, 0.5])  # reaches 4 cm down: both platforms fit
    choice = surfaces.choose_support(found, P, lo, hi)
    platforms = [
        i
        for i in choice.fits
        if abs(choice.surfaces[i].height_m) < 0.001 or abs(choice.surfaces[i].height_m - 0.05) < 0.001
    ]
    assert choice.ambiguous and len(platforms) == 2
    obs = Observation(
        rgb=np.zeros((48, 64, 3), np.uint8),
        depth_m=np.ones((48, 64), np.float32),
        camera=tripod_camera(64, 48),
        instruction="Put the block on the platform.",
        gripper=GripperState(pose=Pose(position=(0.4, 0.0, 0.3), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=0.05),
    )
    high = next(i for i in platforms if choice.surfaces[i].height_m > 0.02)
    vlm = ScriptedBackend([json.dumps({"reasoning": "the blocks stand on the raised one", "surface": high})])
    picked = surfaces.ask_support(obs, choice, vlm)
    assert picked.index == high and not picked.ambiguous
    req = vlm.requests[0]
    assert req.role == "support" and len(req.context["surfaces"]) == len(choice.fits)  # only those it reaches
    floor = next(i for i, s in enumerate(choice.surfaces) if s.height_m < -0.5)
    wrong = ScriptedBackend([json.dumps({"reasoning": "the floor", "surface": floor})])
    assert surfaces.ask_support(obs, choice, wrong).index == choice.index  # out of reach: the geometry's choice
    offline = surfaces.ask_support(obs, choice, None)  # the stand-in: the one with most standing on it
    assert offline.index in choice.fits
