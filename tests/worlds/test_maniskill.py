"""The ManiSkill 3 world through its bridge: frames, camera, control and verdict checked against ManiSkill's own
ground truth (the table's collision box, the actors' poses, the env's evaluate()).

The bridge tests are slow (building ManiSkill's env and lavapipe's first frame takes 20 s or more on a CPU; one
world is shared by the module and reset between tests) and need ``simpact worlds install maniskill``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.core.types import Pose, Waypoint
from simpact.errors import MissingDependencyError
from simpact.worlds.bridge import venvs

TOP_DOWN = (0.0, 1.0, 0.0, 0.0)  # simpact's top-down TCP, jaws opening along world y


def _missing() -> str | None:
    if not venvs.installed("maniskill"):
        return "the maniskill venv is not installed (simpact worlds install maniskill)"
    if not venvs.vulkan_env_file().exists():
        return f"no CPU Vulkan driver ({venvs.vulkan_env_file()} is missing; simpact worlds install maniskill)"
    return None


bridge = pytest.mark.skipif(_missing() is not None, reason=_missing() or "")


@pytest.fixture(scope="module")
def world():
    from simpact.worlds.bridge.maniskill.world import ManiSkillWorld

    w = ManiSkillWorld("PushCube-v1", seed=0)
    yield w
    w.close()


@pytest.fixture
def fresh(world):
    world.reset(0)
    return world


def _wp(p, width=0.0, duration=1.0, q=TOP_DOWN) -> Waypoint:
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in p), quat_wxyz=q), gripper_width_m=width, duration_s=duration
    )


# --- the Vulkan environment file (fast) -------------------------------------------------------------------------
def test_the_lavapipe_env_file_is_read_into_variables_with_the_shell_expansion_it_uses(tmp_path, monkeypatch):
    """env.sh's export line gives VK_ICD_FILENAMES, XDG_RUNTIME_DIR and LD_LIBRARY_PATH prepended to the old one."""
    icd = tmp_path / "lvp_icd.json"
    icd.write_text("{}")
    (tmp_path / "env.sh").write_text(
        f"export VK_ICD_FILENAMES={icd} LD_LIBRARY_PATH={tmp_path}/lib${{LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}} "
        f"XDG_RUNTIME_DIR={tmp_path}/xdg\n"
    )
    monkeypatch.setenv("SIMPACT_VULKAN_ENV", str(tmp_path / "env.sh"))
    got = venvs.vulkan_env({"LD_LIBRARY_PATH": "/opt/a"})
    assert got == {
        "VK_ICD_FILENAMES": str(icd),
        "LD_LIBRARY_PATH": f"{tmp_path}/lib:/opt/a",
        "XDG_RUNTIME_DIR": f"{tmp_path}/xdg",
    }
    assert venvs.vulkan_env({})["LD_LIBRARY_PATH"] == f"{tmp_path}/lib"


def test_a_missing_lavapipe_env_file_names_the_install_command(tmp_path, monkeypatch):
    """No env.sh: a MissingDependencyError that says `simpact worlds install maniskill`."""
    monkeypatch.setenv("SIMPACT_VULKAN_ENV", str(tmp_path / "nowhere" / "env.sh"))
    with pytest.raises(MissingDependencyError, match="simpact worlds install maniskill"):
        venvs.vulkan_env()


def test_installing_the_vulkan_driver_runs_the_configured_script_into_the_env_files_folder(tmp_path, monkeypatch):
    """install_vulkan() runs $SIMPACT_LAVAPIPE_SCRIPT with the folder of $SIMPACT_VULKAN_ENV, which it must fill."""
    script = tmp_path / "install_lavapipe.sh"
    script.write_text('#!/bin/bash\nmkdir -p "$1" && echo "export X_FROM=$1" > "$1/env.sh"\n')
    monkeypatch.setenv("SIMPACT_LAVAPIPE_SCRIPT", str(script))
    monkeypatch.setenv("SIMPACT_VULKAN_ENV", str(tmp_path / "lvp" / "env.sh"))
    assert venvs.install_vulkan() == tmp_path / "lvp" / "env.sh"
    assert venvs.vulkan_env({}) == {"X_FROM": str(tmp_path / "lvp")}


def test_the_pushcube_instruction_says_the_goal_in_the_robots_frame():
    """PushCube's goal 20 cm along world +x is "20 cm forward" for a base facing +x, "to the left" for one facing -y."""
    from simpact.worlds.bridge.maniskill.world import instruction_for

    objs = [{"position_m": [0.05, -0.04, 0.02]}]
    facing_x = Pose(position=(-0.615, 0.0, 0.0))
    text = instruction_for("PushCube-v1", objs, [0.25, -0.04, 0.001], {"goal_radius": 0.1}, facing_x)
    assert text.startswith("Push the blue cube 20 cm forward of where it is now, to within 10 cm")
    facing_minus_y = Pose(quat_wxyz=(math.cos(-math.pi / 4), 0.0, 0.0, math.sin(-math.pi / 4)))
    text = instruction_for("PushCube-v1", objs, [0.25, -0.04, 0.001], {"goal_radius": 0.1}, facing_minus_y)
    assert "20 cm to the left" in text and "forward" not in text


# --- the bridge (slow) ------------------------------------------------------------------------------------------
@pytest.mark.slow
@bridge
def test_the_back_projected_table_is_flat_at_the_true_table_height(fresh):
    """Depth back-projected with K and T_world_cam puts the table plane level (< 0.1 deg) within 2 mm of the top of
    ManiSkill's table collision box (z = 0), with under 1 mm of scatter."""
    obs = fresh.observe()
    P = obs.points_world().reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    near = P[(np.abs(P[:, 2] - fresh.table_top_z_m) < 0.02) & (np.abs(P[:, 0]) < 0.4) & (np.abs(P[:, 1]) < 0.5)]
    assert len(near) > 0.2 * obs.depth_m.size, f"only {len(near)} table points near z = {fresh.table_top_z_m}"
    coef, *_ = np.linalg.lstsq(np.c_[near[:, :2], np.ones(len(near))], near[:, 2], rcond=None)
    tilt_deg = math.degrees(math.atan(math.hypot(coef[0], coef[1])))
    assert abs(fresh.table_top_z_m) < 1e-4  # ManiSkill's table top is its world's z = 0
    assert tilt_deg < 0.1
    assert abs(np.median(near[:, 2]) - fresh.table_top_z_m) < 0.002
    assert np.std(near[:, 2] - near[:, :2] @ coef[:2] - coef[2]) < 0.001


@pytest.mark.slow
@bridge
def test_observe_gives_a_calibrated_frame_with_the_blue_cube_in_view(fresh):
    """The observation is valid (robot base at x = -0.615 facing +x, open gripper top-down) and its depth puts a few
    hundred blue pixels inside the cube's ground-truth box."""
    obs = fresh.observe()
    assert obs.rgb.shape == (512, 512, 3) and obs.rgb.dtype == np.uint8
    np.testing.assert_allclose(obs.robot_base.position, (-0.615, 0.0, 0.0), atol=1e-6)
    assert abs(obs.robot_base.q[0]) > 0.9999
    assert 0.075 < obs.gripper.width_m < 0.081
    R = obs.gripper.pose.as_matrix()[:3, :3]
    assert R[2, 2] < -0.99  # the approach axis points down
    cube = fresh.ground_truth()[0]
    assert cube["shape"] == "box"
    np.testing.assert_allclose(cube["size_m"], [0.04] * 3, atol=1e-6)
    c, half = np.asarray(cube["position_m"]), np.asarray(cube["size_m"]) / 2
    P = obs.points_world()
    inside = np.all(np.abs(P - c) <= half + 0.002, axis=-1)
    assert inside.sum() > 100, f"{inside.sum()} pixels inside the cube"
    r, g, b = obs.rgb[inside].astype(float).mean(axis=0)
    assert b > 1.5 * r and b > 1.5 * g, (r, g, b)


@pytest.mark.slow
@bridge
def test_a_commanded_tcp_pose_is_read_back_with_the_pads_along_its_y_axis(fresh):
    """A top-down pose yawed 45 deg with 4 cm between the pads: the TCP reads back within 2 mm and 1 deg (no fixed
    rotation between simpact's TCP and ManiSkill's panda_hand_tcp), the pads lie on its y axis, centred on it, and
    the width is the pads' distance."""
    c, s = math.cos(math.pi / 8), math.sin(math.pi / 8)
    q = (0.0, c, s, 0.0)  # yaw 45 deg about world z, then top-down
    target = np.array([0.02, 0.08, 0.15])
    ex = fresh.execute([_wp(target, width=0.04, duration=1.5, q=q)])
    assert ex.ok, ex.failure
    got = fresh.proprioception()
    np.testing.assert_allclose(got["tcp_m"], target, atol=0.002)
    angle = 2 * math.degrees(math.acos(min(1.0, abs(float(np.dot(got["tcp_quat_wxyz"], q))))))
    assert angle < 1.0
    left, right = np.asarray(got["fingertips_m"])
    y_axis = Pose(quat_wxyz=tuple(got["tcp_quat_wxyz"])).as_matrix()[:3, 1]
    along = (right - left) / np.linalg.norm(right - left)
    assert abs(float(along @ y_axis)) > 0.999
    np.testing.assert_allclose((left + right) / 2, got["tcp_m"], atol=0.002)
    assert abs(got["width_m"] - 0.04) < 0.002
    assert abs(np.linalg.norm(right - left) - got["width_m"]) < 0.001


@pytest.mark.slow
@bridge
def test_a_straight_push_moves_the_cube_forward_and_the_tcp_ends_on_the_last_waypoint(fresh):
    """Closed fingers lowered behind the cube and moved 15 cm along +x push it at least 8 cm forward with under
    1 cm sideways; the TCP ends within 1 cm of the last waypoint and the gripper touched the cube."""
    c0 = np.asarray(fresh.ground_truth()[0]["position_m"])
    behind = c0 + [-0.05, 0.0, 0.0]
    behind[2] = 0.025  # the fingertips 1 cm below the TCP, 1.5 cm over the table: into the cube's side
    wps = [
        _wp(behind + [0, 0, 0.08], duration=2.0),
        _wp(behind, duration=1.0),
        _wp(behind + [0.15, 0.0, 0.0], duration=3.0),
    ]
    ex = fresh.execute(wps)
    assert ex.ok, ex.failure
    c1 = np.asarray(fresh.ground_truth()[0]["position_m"])
    assert c1[0] - c0[0] > 0.08 and abs(c1[1] - c0[1]) < 0.01, (c0, c1)
    assert np.linalg.norm(np.asarray(ex.observation.gripper.pose.position) - wps[-1].pose.p) < 0.01
    assert ex.contacts.get("gripper|cube")


@pytest.mark.slow
@bridge
def test_the_verdict_is_the_benchmarks_own_success(fresh):
    """False at reset (the cube 20 cm from the goal); after a push that ends within the goal radius the verdict
    turns true, in agreement with the ground-truth distance to ManiSkill's goal."""
    v0 = fresh.verdict()
    assert v0.success is False and abs(v0.metrics["cube_to_goal_m"] - 0.2) < 1e-3
    c0 = np.asarray(fresh.ground_truth()[0]["position_m"])
    behind = np.array([c0[0] - 0.05, c0[1], 0.025])
    ex = fresh.execute(
        [
            _wp(behind + [0, 0, 0.08], duration=2.0),
            _wp(behind, duration=1.0),
            _wp(behind + [0.16, 0.0, 0.0], duration=3.0),
            _wp(behind + [0.16, 0.0, 0.1], duration=1.0),
        ]
    )
    assert ex.ok, ex.failure
    c1 = np.asarray(fresh.ground_truth()[0]["position_m"])
    inside = np.linalg.norm(c1[:2] - fresh.goal_m[:2]) < fresh.params["goal_radius"] and c1[2] < 0.025
    assert inside, (c1, fresh.goal_m)
    assert ex.verdict.success is True and fresh.verdict().success is True


@pytest.mark.slow
@bridge
def test_an_unreachable_waypoint_is_a_fault_and_one_outside_the_box_is_refused(fresh):
    """A pose in the workspace box but beyond the Panda's reach ends execute with an IK fault (no exception); one
    outside the box is refused before any motion."""
    ex = fresh.execute([_wp([0.2, 0.35, 0.02], width=0.08, duration=2.0)])
    assert ex.failure and "IK" in ex.failure
    before = fresh.proprioception()["steps"]
    ex = fresh.execute([_wp([0.6, 0.0, 0.1], width=0.08, duration=1.0)])
    assert ex.failure and "outside the workspace" in ex.failure
    assert fresh.proprioception()["steps"] == before
