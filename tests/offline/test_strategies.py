"""The offline stand-in: task patterns, proposals inside the workspace, gates at their thresholds, local search."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from simpact.actions.action2pose import action_to_waypoints
from simpact.actions.parse import parse_proposals
from simpact.core import geometry as geo
from simpact.core.types import GripperState, Pose, WorkspaceLimits
from simpact.errors import SimpactError
from simpact.offline.backend import OfflineBackend
from simpact.offline.strategies.dough import footprint_sides
from simpact.vlm.prompts import judge_outcome
from simpact.vlm.protocol import VLMRequest
from simpact.vlm.schemas import JudgeWire, OptimizeProposalSetWire, SampleProposalSetWire, SelectWire

DOWN = [0.0, 1.0, 0.0, 0.0]
WS = {"x": [0.2, 0.8], "y": [-0.4, 0.4], "z": [0.005, 0.5]}


def box(p, size, yaw=0.0):
    return {
        "kind": "rigid",
        "shape": "box",
        "position": list(p),
        "orientation": list(geo.yaw_quat(yaw)),
        "yaw": yaw,
        "size": list(size),
    }


def cloud(c, half, n=6, z=0.02):
    g = np.linspace(-1, 1, n)
    K = [[c[0] + half[0] * a, c[1] + half[1] * b, z] for a in g for b in g]
    return {
        "kind": "deformable",
        "solver": "mpm",
        "material": "plasticine",
        "position": [c[0], c[1], z],
        "keypoints": K,
        "bbox": {"min": [c[0] - half[0], c[1] - half[1], 0.0], "max": [c[0] + half[0], c[1] + half[1], 2 * z]},
    }


def rope(e0, e1, n=20):
    P = [[e0[0] + (e1[0] - e0[0]) * t, e0[1] + (e1[1] - e0[1]) * t, 0.006] for t in np.linspace(0, 1, n)]
    return {
        "kind": "deformable",
        "solver": "pd",
        "material": "rope",
        "position": np.mean(P, 0).tolist(),
        "keypoints": P,
        "bbox": {"min": np.min(P, 0).tolist(), "max": np.max(P, 0).tolist()},
        "centerline": P,
        "ends": [P[0], P[-1]],
        "free_end": 1,
    }


CAMERA = {
    "T_world_cam": geo.look_at(np.array([1.1, 0.0, 0.62]), np.array([0.48, 0.0, 0.0])).tolist(),
    "intrinsics": {"fx": 600.0, "fy": 600.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480},
}
TASKS = {
    "non_toppling_push": (
        "Push the white carton forward to align horizontally with the others.",
        {
            "white_carton": box([0.45, 0.0, 0.1], [0.07, 0.07, 0.2]),
            "carton_1": box([0.56, 0.13, 0.1], [0.07, 0.07, 0.2]),
            "carton_2": box([0.56, -0.13, 0.1], [0.07, 0.07, 0.2]),
        },
    ),
    "bowl_stacking": (
        "Grasp the pink bowl at its edge and stack it with the blue bowl.",
        {
            "pink_bowl": {**box([0.45, 0.1, 0.03], [0.12, 0.12, 0.06]), "shape": "bowl"},
            "blue_bowl": {**box([0.5, -0.12, 0.035], [0.15, 0.15, 0.07]), "shape": "bowl"},
        },
    ),
    "pivoting": (
        "Make the red pocky box lean vertically against the brown box.",
        {
            "red_pocky_box": box([0.45, 0.0, 0.01], [0.15, 0.04, 0.02]),
            "brown_box": box([0.58, 0.0, 0.08], [0.1, 0.2, 0.16]),
        },
    ),
    "shape_rope": (
        "Grab the free end of the rope and arrange the rope to a U shape.",
        {"rope": rope([0.4, -0.15], [0.4, 0.15])},
    ),
    "shape_dough": (
        "Squeeze the Play-Doh to a square shape with equal sides.",
        {"play_doh": cloud([0.5, 0.0], [0.045, 0.025])},
    ),
    "avoid_obstacle": (
        "Push the orange bottle around the box to the image's bottom-right.",
        {
            "orange_bottle": {**box([0.4, -0.1, 0.06], [0.06, 0.06, 0.12]), "shape": "cylinder"},
            "box": box([0.5, 0.0, 0.05], [0.08, 0.08, 0.1]),
        },
    ),
    "sweeping": (
        "Sweep the coffee beans into the purple box.",
        {
            "coffee_beans": cloud([0.4, 0.1], [0.03, 0.03], z=0.006),
            "purple_box": box([0.55, -0.05, 0.01], [0.14, 0.14, 0.02]),
        },
    ),
}


def scene(objects, **extra):
    return {
        "gripper": {"position": [0.35, 0.0, 0.3], "orientation": DOWN, "width": 0.08},
        "workspace": WS,
        "table_z": 0.0,
        "objects": objects,
        "camera": CAMERA,
        **extra,
    }


def ask(role, schema=None, **ctx):
    return OfflineBackend().complete(VLMRequest(role=role, system="", text="", schema=schema, context=ctx))


def sample(task, seed=0, call=0, n=5):
    instr, objs = TASKS[task]
    return ask(
        "sample", SampleProposalSetWire, instruction=instr, scene=scene(objs), n_proposals=n, call_index=call, seed=seed
    )


def entry(objs_final, proposal=None, width=0.1, contacts=None, gripper_z=0.3, gripper_xy=(0.3, 0.0)):
    snap = {
        "waypoint_index": 0,
        "gripper": {"position": [*gripper_xy, gripper_z], "orientation": DOWN, "width": width},
        "objects": objs_final,
    }
    return {
        "index": 0,
        "proposal": proposal or {"description": "", "action_sequence": []},
        "context": {"snapshots": [snap], "ok": True, "failure": None, "contacts": contacts or {}},
        "initial": snap,
        "verdict": None,
        "error": None,
    }


def judge(task, objs_final, **kw):
    """The judge role with exactly what the judge prompt carries: the scene before and the outcome."""
    instr, objs = TASKS[task]
    e = entry(objs_final, **kw)
    out = judge_outcome(e["initial"], e["context"]["snapshots"][-1], e["context"]["contacts"])
    r = ask("judge", JudgeWire, instruction=instr, scene=scene(objs), outcome=out)
    return r.parsed


@pytest.mark.parametrize("task", sorted(TASKS))
def test_each_task_pattern_yields_parseable_proposals_inside_the_workspace(task):
    """Every lab pattern gives n proposals that the action parser accepts and that stay inside the workspace."""
    reply = sample(task, n=4)
    ps = parse_proposals(reply.text)
    assert len(ps.action_proposals) == 4 and reply.parsed is not None
    start = GripperState(pose=Pose(position=(0.35, 0.0, 0.3), quat_wxyz=tuple(DOWN)), width_m=0.08)
    for p in ps.action_proposals:
        action_to_waypoints(p.action_sequence, start, workspace=WorkspaceLimits(**WS))  # raises if outside
        assert p.description.startswith("[offline heuristic, not a VLM]")


def test_an_unknown_instruction_is_refused_with_a_pointer_to_a_vlm_backend():
    """Instructions outside the seven patterns raise, naming a real backend to use instead."""
    with pytest.raises(SimpactError, match="--vlm gemini"):
        ask("sample", instruction="Fold the towel in half.", scene=scene({}), n_proposals=2, call_index=0, seed=0)


def test_proposals_are_deterministic_and_differ_across_calls():
    """Same seed and call index: same text; another call index: different proposals."""
    assert sample("non_toppling_push", 3, 1).text == sample("non_toppling_push", 3, 1).text
    assert sample("non_toppling_push", 3, 1).text != sample("non_toppling_push", 3, 2).text


def carton(x, tilt_deg=0.0, y=0.0):
    q = geo.rpy_to_quat(math.radians(tilt_deg), 0.0, 0.0)
    return {"position": [x, y, 0.1], "orientation": list(q)}


def push_final(x, tilt=0.0):
    return {"white_carton": carton(x, tilt), "carton_1": carton(0.56, y=0.13), "carton_2": carton(0.56, y=-0.13)}


@pytest.mark.parametrize(
    "x,tilt,ok",
    [
        (0.56, 0.0, True),
        (0.56 - 0.0195, 0.0, True),
        (0.56 - 0.0205, 0.0, False),
        (0.56 + 0.0195, 14.5, True),
        (0.56, 15.5, False),
    ],
)
def test_push_gate_holds_at_its_thresholds(x, tilt, ok):
    """Alignment within 2 cm of the row's mean x and tilt below 15 degrees, measured from the final state."""
    assert judge("non_toppling_push", push_final(x, tilt)).success is ok


def bowls(dx, dz=0.03, tilt=0.0):
    q = geo.rpy_to_quat(math.radians(tilt), 0.0, 0.0)
    return {
        "pink_bowl": {"position": [0.5 + dx, -0.12, dz], "orientation": list(q)},
        "blue_bowl": {"position": [0.5, -0.12, 0.035], "orientation": [1, 0, 0, 0]},
    }


@pytest.mark.parametrize("dx,width,ok", [(0.0, 0.1, True), (0.069, 0.1, True), (0.071, 0.1, False), (0.0, 0.0, False)])
def test_bowl_gate_needs_the_centre_inside_the_rim_and_a_release(dx, width, ok):
    """Pink centre within the blue rim radius minus 5 mm, and the gripper opened."""
    assert judge("bowl_stacking", bowls(dx), width=width).success is ok


@pytest.mark.parametrize("gripper_z,ok", [(0.045, False), (0.09, True)])
def test_bowl_gate_needs_the_open_hand_away_from_the_pink_bowl(gripper_z, ok):
    """Released means open and at least 2 cm clear of the pink bowl: an open hand still down in it has not let go."""
    assert judge("bowl_stacking", bowls(0.0), width=0.1, gripper_xy=(0.5, -0.12), gripper_z=gripper_z).success is ok


def standing_box(from_vertical_deg, gap):
    """The 15 x 4 x 2 cm box standing on its end, leaning towards +x, its nearest point ``gap`` from the support's
    near face (x = 0.53)."""
    a = math.radians(from_vertical_deg)
    q = geo.rpy_to_quat(0.0, -(math.pi / 2 - a), 0.0)  # long (x) axis tilted up to ``a`` from vertical
    R = geo.quat_to_matrix(q)
    half = np.array([0.075, 0.02, 0.01])
    reach = float(np.abs(R[0]) @ half)
    lift = float(np.abs(R[2]) @ half)
    return {
        "red_pocky_box": {"position": [0.53 - gap - reach, 0.0, lift], "orientation": list(q)},
        "brown_box": {"position": [0.58, 0.0, 0.08], "orientation": [1, 0, 0, 0]},
    }


@pytest.mark.parametrize("deg,gap,ok", [(16.0, 0.0, True), (18.0, 0.0, False), (10.0, 0.01, False), (80.0, 0.0, False)])
def test_pivot_gate_needs_the_long_axis_within_seventeen_degrees_of_vertical_touching_the_support(deg, gap, ok):
    """Long axis within 17 deg of vertical (the lab's 20 minus a 3 deg margin) and touching the support."""
    assert judge("pivoting", standing_box(deg, gap)).success is ok


def test_pivot_optimizer_plan_pitches_the_gripper_with_the_box():
    """The optimizer's move format pitches the TCP: 90 deg less the approach angle from down on the approach,
    back to down for the tip."""
    from simpact.offline import gates

    instr, objs = TASKS["pivoting"]
    from simpact.offline.plan import SceneView
    from simpact.offline.strategies import match_task

    task = match_task(instr)
    plan = task.build(SceneView(scene(objs)), instr, task.defaults)
    acts = parse_proposals({"action_proposals": [plan.proposal("optimize")]}).action_proposals[0].action_sequence
    start = GripperState(pose=Pose(position=(0.35, 0.0, 0.3), quat_wxyz=tuple(DOWN)), width_m=0.08)
    wps = action_to_waypoints(acts, start, workspace=WorkspaceLimits(**WS))
    down = np.array([0.0, 0.0, -1.0])
    tilts = [
        math.degrees(math.acos(np.clip(geo.quat_to_matrix(np.asarray(w.pose.quat_wxyz))[:, 2] @ down, -1, 1)))
        for w in wps
    ]
    np.testing.assert_allclose(max(tilts), 90.0 - gates.PIVOT_APPROACH_DEG, atol=0.05)
    np.testing.assert_allclose(tilts[-1], 0.0, atol=0.05)


def u_rope(width, depth, n=30):
    t = np.linspace(0, 1, n)
    pts = []
    for s in t:  # down one side, across, up the other: a rectangle-ish U
        if s < 1 / 3:
            pts.append([0.4 + depth * 3 * s, -width / 2])
        elif s < 2 / 3:
            pts.append([0.4 + depth, -width / 2 + width * (3 * s - 1)])
        else:
            pts.append([0.4 + depth * (1 - (3 * s - 2)), width / 2])
    P = [[x, y, 0.006] for x, y in pts]
    return {
        "rope": {
            "position": np.mean(P, 0).tolist(),
            "keypoints": P,
            "centerline": P,
            "bbox": {"min": np.min(P, 0).tolist(), "max": np.max(P, 0).tolist()},
        }
    }


@pytest.mark.parametrize("w,d,ok", [(0.1, 0.1, True), (0.1, 0.051, True), (0.1, 0.049, False), (0.1, 0.21, False)])
def test_rope_gate_is_the_opening_ratio_between_half_and_two(w, d, ok):
    """Ratio width / depth of the ordered centreline in [0.5, 2] passes; outside fails."""
    assert judge("shape_rope", u_rope(w, d)).success is ok


@pytest.mark.parametrize("hx,ok", [(0.03, True), (0.0374, True), (0.0376, False)])
def test_dough_gate_is_the_footprint_side_ratio(hx, ok):
    """Long over short side of the keypoints' minimum-area rectangle at most 1.5."""
    assert judge("shape_dough", {"play_doh": cloud([0.5, 0.0], [hx, 0.025])}).success is ok


def test_footprint_sides_of_a_rotated_rectangle_match_its_extents():
    """The minimum-area rectangle recovers a 6 x 2 cm rectangle turned by 30 degrees."""
    a = math.radians(30)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    P = np.array([[x, y] for x in np.linspace(-0.03, 0.03, 7) for y in np.linspace(-0.01, 0.01, 3)]) @ R.T
    long_, short, heading = footprint_sides(P)
    np.testing.assert_allclose([long_, short], [0.06, 0.02], atol=1e-9)
    assert abs(math.sin(heading - a)) < 1e-6


@pytest.mark.parametrize(
    "cx,ok", [(0.55, True), (0.55 + 0.07 - 0.03 - 0.0005, True), (0.55 + 0.07 - 0.03 + 0.0005, False)]
)
def test_sweep_gate_needs_every_bean_keypoint_in_the_box_footprint(cx, ok):
    """All keypoints inside the box's 14 cm footprint passes; one cloud edge outside fails."""
    assert judge("sweeping", {"coffee_beans": cloud([cx, -0.05], [0.03, 0.03], z=0.006)}).success is ok


def bottle_at_pixel(u, v):
    from simpact.offline.plan import SceneView
    from simpact.offline.strategies.avoid import image_table_point

    p = image_table_point(SceneView(scene({})), u, v)
    return {
        "orange_bottle": {"position": [p[0], p[1], 0.06], "orientation": [1, 0, 0, 0]},
        "box": {"position": [0.5, 0.0, 0.05], "orientation": [1, 0, 0, 0]},
    }


@pytest.mark.parametrize("u,v,ok", [(480, 360, True), (381, 360, True), (379, 360, False), (480, 441, False)])
def test_avoid_gate_needs_the_bottle_base_in_the_bottom_right_quadrant_with_a_margin(u, v, ok):
    """The base pixel inside the quadrant inset 40 px from the centre lines and 20 px from the border, 20 px more."""
    assert judge("avoid_obstacle", bottle_at_pixel(u, v)).success is ok


def test_avoid_gate_fails_on_contact_with_the_obstacle():
    """At the quadrant's centre but having touched the obstacle fails."""
    assert not judge("avoid_obstacle", bottle_at_pixel(480, 360), contacts={"orange_bottle|box": True}).success


def test_avoid_obstacle_without_a_camera_names_the_field_it_needs():
    """'Bottom-right of the image' cannot be known without scene['camera']['T_world_cam']."""
    instr, objs = TASKS["avoid_obstacle"]
    sc = scene(objs)
    del sc["camera"]
    with pytest.raises(SimpactError, match="T_world_cam"):
        ask("sample", instruction=instr, scene=sc, n_proposals=2, call_index=0, seed=0)


def _best_push(x_final, tilt, z_frac=0.3, reach=1.0):
    instr, objs = TASKS["non_toppling_push"]
    prop = {"description": f"push (params: z_frac={z_frac:.4f}, reach={reach:.4f})", "action_sequence": []}
    e = entry(push_final(x_final, tilt), proposal=prop)
    r = ask(
        "optimize", OptimizeProposalSetWire, instruction=instr, scene=scene(objs), rollouts=[e], iteration=0, seed=0
    )
    p = parse_proposals(r.text).action_proposals[0]
    from simpact.offline.strategies import read_params

    return read_params(p.description), p


def test_optimize_pushes_further_after_stopping_short_and_lower_after_toppling():
    """3 cm short -> a longer reach; toppled -> a lower push; both in the optimizer's move format."""
    short, prop = _best_push(0.53, 0.0)
    assert short["reach"] > 1.0 and all(a.type in ("move", "gripper_control") for a in prop.action_sequence)
    toppled, _ = _best_push(0.56, 80.0, z_frac=0.5)
    assert toppled["z_frac"] < 0.5 * 1.1


def test_select_picks_the_rollout_closest_to_success():
    """Of a toppled, a short and an aligned push, the aligned one is chosen."""
    instr, objs = TASKS["non_toppling_push"]
    rolls = [entry(push_final(0.56, 60.0)), entry(push_final(0.50)), entry(push_final(0.555))]
    r = ask("select", SelectWire, instruction=instr, scene=scene(objs), rollouts=rolls)
    assert r.parsed.best_index == 2


def test_physics_questions_come_from_the_material_table():
    """Q2 for a carton and Q5 for Play-Doh come from the stand-in's table of common materials, marked as not a VLM."""
    from simpact.perception.physics import MPMAnswer, RigidAnswer

    q2 = ask("physics", RigidAnswer, question="Q2", object_name="white carton", instruction="")
    assert q2.parsed.mass_kg > 0 and "not a VLM" in json.loads(q2.text)["reasoning"]
    q5 = ask("physics", MPMAnswer, question="Q5", object_name="play-doh", instruction="")
    assert q5.parsed.material == "plasticine"


def test_rope_free_end_defaults_to_the_end_away_from_the_clamp():
    """Without perception's free_end, the end farther from the nearest rigid object (the clamp) is grabbed."""
    from simpact.offline.plan import SceneView
    from simpact.offline.strategies.rope import _free_end

    ends = np.array([[0.3, 0.0, 0.005], [0.75, 0.0, 0.005]])
    for clamp_x, want in ((0.28, 1), (0.77, 0)):
        view = SceneView(
            {
                "objects": {
                    "rope": {"kind": "deformable", "ends": ends.tolist()},
                    "clamp": {"kind": "rigid", "position": [clamp_x, 0.0, 0.02]},
                },
                "workspace": {"x": [0, 1], "y": [-1, 1], "z": [0, 1]},
                "gripper": {"position": [0.4, 0, 0.25]},
            }
        )
        assert _free_end(view, "rope", ends) == want


def _sweep_tcp_path(objs):
    """The TCP positions (world, m) of a sweeping proposal, in order."""
    reply = ask(
        "sample",
        SampleProposalSetWire,
        instruction=TASKS["sweeping"][0],
        scene=scene(objs),
        n_proposals=1,
        call_index=0,
        seed=0,
    )
    start = GripperState(pose=Pose(position=(0.35, 0.0, 0.3), quat_wxyz=tuple(DOWN)), width_m=0.08)
    seq = parse_proposals(reply.text).action_proposals[0].action_sequence
    return np.array([w.pose.position for w in action_to_waypoints(seq, start, workspace=WorkspaceLimits(**WS))])


DUSTPAN = {
    "open_side": "-x",
    "wall_thickness": 0.006,
    "floor_height": 0.004,
    "ramp_length": 0.035,
    "wing_count": 2,
    "wing_length": 0.07,
    "wing_angle_deg": 30.0,
    "mouth_direction": [-1.0, 0.0],
}


def _dustpan(**over):
    return {**TASKS["sweeping"][1]["purple_box"], "container": {**DUSTPAN, **over}}


def test_sweep_strokes_stay_inside_the_box_walls_past_the_mouth():
    """Every low TCP point inside the box footprint keeps the 8 cm paddle 3 mm clear of the perceived 6 mm walls."""
    objs = {"coffee_beans": cloud([0.4, -0.04], [0.03, 0.03], z=0.006), "purple_box": _dustpan()}
    P = _sweep_tcp_path(objs)  # the box (14 x 14 cm at (0.55, -0.05)) opens towards the pile (-x)
    local = P[:, :2] - np.array([0.55, -0.05])
    low_inside = (P[:, 2] < 0.03) & (np.abs(local[:, 0]) < 0.07) & (np.abs(local[:, 1]) < 0.07)
    assert low_inside.sum() >= 3  # the centre stroke and both flanks end deep in the box
    assert np.abs(local[low_inside, 1]).max() <= 0.07 - 0.006 - 0.04 - 0.003 + 2e-4  # actions carry 0.1 mm
    flank = np.abs(local[P[:, 2] < 0.03, 1]).max()
    assert flank + 0.04 > 0.07 + 0.02  # before the mouth the paddle's end reaches 2 cm past the walls (the funnel)


def test_sweep_strokes_follow_the_perceived_container_not_fixed_dimensions():
    """Wider wings widen the flank strokes; a longer ramp starts the strokes' climb farther out; a box with no
    container geometry gets straight flanks. The stand-in measures, it does not know the lab's dustpan."""
    beans = cloud([0.4, -0.04], [0.03, 0.03], z=0.006)

    def widest(box):
        P = _sweep_tcp_path({"coffee_beans": beans, "purple_box": box})
        return float(np.abs(P[P[:, 2] < 0.03, 1] + 0.05).max())

    assert widest(_dustpan(wing_angle_deg=40.0)) > widest(_dustpan(wing_angle_deg=20.0)) + 0.005
    assert widest(_dustpan(wing_length=0.1)) > widest(_dustpan(wing_length=0.05))
    plain = dict(TASKS["sweeping"][1]["purple_box"])
    assert widest(plain) < widest(_dustpan())


def test_a_replan_after_a_partial_sweep_goes_for_the_beans_left_outside():
    """With most keypoints already in the box, the strokes start behind the two left in front of it."""
    K = [[0.55 + dx, -0.05 + dy, 0.006] for dx in (-0.03, 0.0, 0.03) for dy in (-0.03, 0.0, 0.03)]
    K += [[0.43, -0.05, 0.006], [0.44, -0.04, 0.006]]
    beans = {
        "kind": "deformable",
        "solver": "mpm",
        "material": "sand",
        "position": np.mean(K, 0).tolist(),
        "keypoints": K,
        "bbox": {"min": np.min(K, 0).tolist(), "max": np.max(K, 0).tolist()},
    }
    P = _sweep_tcp_path({"coffee_beans": beans, "purple_box": TASKS["sweeping"][1]["purple_box"]})
    first_low = P[np.argmax(P[:, 2] < 0.03)]
    assert first_low[0] < 0.43 - 0.02  # behind the stragglers (the box lies along +x from them)
    assert abs(first_low[1] - (-0.045)) < 0.01  # in line with them
