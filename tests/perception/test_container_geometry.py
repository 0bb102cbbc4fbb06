"""An open container's measured geometry reaches the scene, its file and the planner's context: the lab's dustpan
(development seeds) against its true build, and a small closed tray with no opening."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from synthetic import Prim, render

from simpact.core.scene import SceneSpec
from simpact.lab import make
from simpact.perception.pipeline import perceive, write_scene_dir
from simpact.planning.context import scene_context

DEV_SEEDS = (0, 1, 2, 3, 4)  # lab seeds 0-99 are for development; never test or tune on 100+
WALL_TOL_M = 0.0015
FLOOR_TOL_M = 0.0015
RAMP_TOL_M = 0.006
WING_LENGTH_TOL_M = 0.01
WING_ANGLE_TOL_DEG = 3.0
MOUTH_TOL_DEG = 2.0


@cache
def _sweeping(seed: int):
    with make("sweeping", seed) as world:
        obs = world.observe()
        truth = world.ground_truth()["purple_box"]
    return perceive(obs), truth


def _angle_deg(u, v) -> float:
    u, v = np.asarray(u, float), np.asarray(v, float)
    return float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1.0, 1.0))))


@pytest.mark.parametrize("seed", DEV_SEEDS)
def test_the_perceived_dustpan_has_the_labs_walls_floor_ramp_and_wings(seed):
    """Wall thickness and floor within 1.5 mm, ramp within 6 mm, wings within 1 cm and 3 degrees of the build."""
    from simpact.lab.tasks import sweeping as lab

    p, _ = _sweeping(seed)
    c = p.scene.object("purple_box").container
    assert c is not None and c.open_side == "-x" and c.wing_count == 2, c
    np.testing.assert_allclose(c.wall_thickness_m, lab.WALL_T_M, atol=WALL_TOL_M)
    np.testing.assert_allclose(c.floor_height_m, lab.FLOOR_T_M, atol=FLOOR_TOL_M)
    np.testing.assert_allclose(c.ramp_length_m, lab.RAMP_LEN_M, atol=RAMP_TOL_M)
    np.testing.assert_allclose(c.wing_length_m, lab.WING_LEN_M, atol=WING_LENGTH_TOL_M)
    np.testing.assert_allclose(c.wing_angle_deg, np.degrees(lab.WING_ANGLE_RAD), atol=WING_ANGLE_TOL_DEG)


@pytest.mark.parametrize("seed", DEV_SEEDS)
def test_the_context_gives_the_dustpans_mouth_as_a_world_direction(seed):
    """``mouth_direction`` is a unit xy vector within 2 degrees of the way the true mouth faces (the box frame's
    -x: the lab's +x runs from the open side to the back wall)."""
    p, truth = _sweeping(seed)
    ctx = scene_context(p.scene)["objects"]["purple_box"]["container"]
    d = np.asarray(ctx["mouth_direction"])
    np.testing.assert_allclose(np.linalg.norm(d), 1.0, atol=1e-3)
    true_mouth = -np.array([np.cos(truth["yaw_rad"]), np.sin(truth["yaw_rad"])])
    assert _angle_deg(d, true_mouth) < MOUTH_TOL_DEG
    assert ctx["open_side"] == "-x" and ctx["wing_count"] == 2 and ctx["wing_angle_deg"] > 0


def test_the_container_survives_the_scene_file(tmp_path):
    """write_scene_dir then SceneSpec.load gives back the same container description."""
    p, _ = _sweeping(DEV_SEEDS[0])
    loaded = SceneSpec.load(write_scene_dir(p, tmp_path / "scene"))
    assert loaded.object("purple_box").container == p.scene.object("purple_box").container


def test_a_tray_walled_on_all_sides_has_no_opening():
    """A green tray (four 8 mm walls round a thin floor) is a container with open_side None and no ramp or wings;
    its context has no mouth direction."""
    L, W, H, t = 0.16, 0.13, 0.04, 0.008
    green, x0 = (0.15, 0.6, 0.2), 0.52
    tray = [
        Prim("box", (L, W, 0.004), (x0, 0.0), rgb=green),
        Prim("box", (t, W, H), (x0 - L / 2 + t / 2, 0.0), rgb=green),
        Prim("box", (t, W, H), (x0 + L / 2 - t / 2, 0.0), rgb=green),
        Prim("box", (L - 2 * t, t, H), (x0, W / 2 - t / 2), rgb=green),
        Prim("box", (L - 2 * t, t, H), (x0, -W / 2 + t / 2), rgb=green),
    ]
    ball = Prim("sphere", (0.04, 0.04, 0.04), (0.4, 0.15), rgb=(0.8, 0.1, 0.1))
    p = perceive(render([*tray, ball], instruction="Put the red ball into the green box."))
    (box,) = [o for o in p.scene.objects if o.container is not None]
    c = box.container
    assert c.open_side is None and c.ramp_length_m == 0.0 and c.wing_count == 0 and c.wing_angle_deg is None
    np.testing.assert_allclose(np.sort(box.size_m[:2]), [W, L], rtol=0.08)
    ctx = scene_context(p.scene)["objects"][box.name]["container"]
    assert ctx["open_side"] is None and ctx["mouth_direction"] is None
