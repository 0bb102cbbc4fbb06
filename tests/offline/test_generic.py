"""The offline stand-in's generic strategies (push, pull, pick, place, stack, upright) on tiny inline scenes: plans
inside the workspace, gates at their thresholds (half the tolerance in simulation, the tolerance itself for a real
outcome), names resolved with qualifiers, grasps, routes and the upright plan's pitch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.actions.action2pose import action_to_waypoints
from simpact.actions.parse import parse_proposals
from simpact.core import geometry as geo
from simpact.core.types import GripperState, Pose, WorkspaceLimits
from simpact.offline.backend import OfflineBackend
from simpact.offline.grammar import parse
from simpact.offline.plan import SceneView
from simpact.offline.strategies import match_task
from simpact.offline.strategies.generic import resolve, route, top_grasp
from simpact.vlm.prompts import judge_outcome
from simpact.vlm.protocol import VLMRequest
from simpact.vlm.schemas import JudgeWire, OptimizeProposalSetWire, SampleProposalSetWire

DOWN = [0.0, 1.0, 0.0, 0.0]
WS = {"x": [0.2, 0.8], "y": [-0.4, 0.4], "z": [0.005, 0.5]}


def obj(p, size, yaw=0.0, shape="box", **extra):
    q = list(geo.yaw_quat(yaw))
    top = p[2] + size[2] / 2
    return {"kind": "rigid", "shape": shape, "position": list(p), "orientation": q, "yaw": yaw,
            "yaw_deg": math.degrees(yaw), "size": list(size), "top_z": top, **extra}  # fmt: skip


def scene(objects, roles=None):
    return {
        "gripper": {
            "position": [0.45, 0.0, 0.25],
            "orientation": DOWN,
            "width": 0.08,
            "yaw_deg": 0.0,
            "jaw_axis_yaw_deg": 90.0,
        },  # fmt: skip
        "workspace": WS,
        "table_z": 0.0,
        "objects": objects,
        "object_roles": roles or {},
    }


CUBE = obj([0.5, 0.0, 0.02], [0.04, 0.04, 0.04])
TASKS = {
    "push": ("Push the blue cube 20 cm forward of where it is now, to within 10 cm; keep it on the table.",
             {"blue_cube": CUBE}),
    "pull": ("Pull the blue cube 15 cm backward of where it is now, to within 5 cm.", {"blue_cube": CUBE}),
    "pick": ("Pick up the red cube and hold it still 3 cm forward and 6 cm to the right of where it is now, with "
             "its centre 25 cm above the table, to within 2.5 cm.", {"red_cube": CUBE}),
    "stack": ("Stack the red cube on the green cube and let go of it, so that it rests there on its own.",
              {"red_cube": CUBE, "green_cube": obj([0.55, 0.12, 0.02], [0.04, 0.04, 0.04], yaw=0.5)}),
    "place": ("pick up the alphabet soup and place it in the basket",
              {"alphabet_soup": obj([0.45, -0.1, 0.05], [0.06, 0.06, 0.1], shape="cylinder"),
               "basket": obj([0.55, 0.15, 0.04], [0.2, 0.15, 0.08], container={"wall_thickness": 0.005})}),
    "upright": ("Lift the red and blue peg (24 cm long, lying on the table) and stand it upright on one end on the "
                "table.", {"red_and_blue_peg": obj([0.55, 0.05, 0.025], [0.24, 0.05, 0.05], yaw=0.3)}),
}  # fmt: skip
START = GripperState(pose=Pose(position=(0.45, 0.0, 0.25), quat_wxyz=tuple(DOWN)), width_m=0.08)


def ask(role, schema=None, **ctx):
    return OfflineBackend().complete(VLMRequest(role=role, system="", text="", schema=schema, context=ctx))


@pytest.mark.parametrize("task", sorted(TASKS))
def test_each_generic_form_yields_parseable_proposals_inside_the_workspace(task):
    """Every generic form gives n tagged proposals the action parser accepts, inside the workspace."""
    instr, objs = TASKS[task]
    assert match_task(instr).name == task
    reply = ask("sample", SampleProposalSetWire, instruction=instr, scene=scene(objs), n_proposals=4, call_index=0,
                seed=0)  # fmt: skip
    ps = parse_proposals(reply.text)
    assert len(ps.action_proposals) == 4 and reply.parsed is not None
    for p in ps.action_proposals:
        action_to_waypoints(p.action_sequence, START, workspace=WorkspaceLimits(**WS))
        assert p.description.startswith(f"[offline heuristic, not a VLM] {task}:")


def snapshot(objects, width=0.1, tcp=(0.3, 0.0, 0.3)):
    return {"waypoint_index": 0, "gripper": {"position": list(tcp), "orientation": DOWN, "width": width},
            "objects": objects}  # fmt: skip


def judge(task, final, source="simulation", **grip):
    instr, objs = TASKS[task]
    initial = snapshot({n: {k: o[k] for k in ("position", "orientation", "size")} for n, o in objs.items()})
    out = judge_outcome(initial, snapshot(final, **grip), {}, source=source)
    return ask("judge", JudgeWire, instruction=instr, scene=scene(objs), outcome=out).parsed


def at(p, size=(0.04, 0.04, 0.04), yaw=0.0, tilt_deg=0.0):
    return {"position": list(p), "orientation": list(geo.rpy_to_quat(math.radians(tilt_deg), 0.0, yaw)),
            "size": list(size)}  # fmt: skip


@pytest.mark.parametrize("err, source, ok", [(0.049, "simulation", True), (0.051, "simulation", False),
                                             (0.099, "real", True), (0.101, "real", False)])  # fmt: skip
def test_a_push_lands_within_half_the_tolerance_in_simulation_and_within_it_for_real(err, source, ok):
    """ "to within 10 cm": a rollout must end within 5 cm of the goal (a margin for the sim-to-world gap), an
    executed plan's perceived outcome within 10 cm."""
    final = {"blue_cube": at([0.7 + err, 0.0, 0.02])}
    assert judge("push", final, source=source).success is ok


def test_a_push_that_lifted_the_object_fails_when_it_must_stay_on_the_table():
    """ "keep it on the table": an object that ends at the goal but was raised more than 1 cm on the way fails."""
    instr, objs = TASKS["push"]
    task, view = match_task(instr), SceneView(scene(objs))
    mid = snapshot({"blue_cube": at([0.6, 0.0, 0.05])})
    entry = {"initial": snapshot({"blue_cube": at([0.5, 0.0, 0.02])}),
             "context": {"snapshots": [mid, snapshot({"blue_cube": at([0.7, 0.0, 0.02])})]}}  # fmt: skip
    j = task.judge(view, instr, entry)
    assert not j.success and j.metrics["rise_m"] == pytest.approx(0.03)


GOAL = np.array([0.53, -0.06, 0.25])


@pytest.mark.parametrize("dz, width, ok", [(0.0, 0.04, True), (0.011, 0.04, True), (0.013, 0.04, False),
                                           (0.0, 0.1, False)])  # fmt: skip
def test_a_pick_holds_the_object_at_the_goal(dz, width, ok):
    """The centre within 1.25 cm (half of 2.5) of the stated goal, in the closed hand; an open hand holds nothing."""
    final = {"red_cube": at(GOAL + [0, 0, dz])}
    assert judge("pick", final, width=width, tcp=tuple(GOAL)).success is ok


def test_a_held_object_perceived_as_a_column_down_to_the_table_is_read_by_its_top():
    """Perceived anew, a cube held at 25 cm comes back as a 27 cm column standing on the table: its top and known
    height place it at the goal."""
    column = at([GOAL[0], GOAL[1], 0.135], size=(0.04, 0.04, 0.27))
    assert judge("pick", {"red_cube": column}, source="real", width=0.04, tcp=tuple(GOAL)).success


@pytest.mark.parametrize("dx, width, tcp_z, ok", [(0.0, 0.1, 0.2, True), (0.009, 0.1, 0.2, True),
                                                  (0.011, 0.1, 0.2, False), (0.0, 0.0, 0.2, False),
                                                  (0.0, 0.1, 0.07, False)])  # fmt: skip
def test_a_stacked_cube_rests_on_the_support_released(dx, width, tcp_z, ok):
    """Its centre within half the support's half size (1 cm), its bottom on the support's top, the hand open and
    clear of it."""
    along = dx * np.array([math.cos(0.5), math.sin(0.5)])  # along the support's own x axis
    final = {
        "red_cube": at([0.55 + along[0], 0.12 + along[1], 0.06], yaw=0.5),
        "green_cube": at([0.55, 0.12, 0.02], yaw=0.5),
    }
    assert judge("stack", final, width=width, tcp=(0.55, 0.12, tcp_z)).success is ok


def test_a_support_hidden_under_the_placed_object_is_taken_where_it_was():
    """The green cube seen as a 2 cm sliver under the red one (a real outcome) is read at its earlier pose."""
    final = {"red_cube": at([0.56, 0.12, 0.06], yaw=0.5), "green_cube": at([0.565, 0.13, 0.02], (0.048, 0.02, 0.04))}
    assert judge("stack", final, source="real", tcp=(0.55, 0.12, 0.2)).success


@pytest.mark.parametrize("tilt, ok", [(3.5, True), (4.5, False)])
def test_upright_means_the_long_axis_within_four_degrees_of_vertical(tilt, ok):
    """The peg standing on its end, released: 3.5 degrees from vertical passes, 4.5 fails."""
    q = geo.quat_multiply(geo.rpy_to_quat(math.radians(tilt), 0, 0), geo.rpy_to_quat(0, -math.pi / 2, 0))
    final = {"red_and_blue_peg": {"position": [0.55, 0.05, 0.12], "orientation": list(q), "size": [0.24, 0.05, 0.05]}}
    assert judge("upright", final, tcp=(0.4, 0.05, 0.3)).success is ok


def test_the_upright_plan_ends_with_the_hand_pointing_ahead_and_aside_and_released_low():
    """The optimizer's rendering pitches the hand a quarter turn: it ends horizontal, pointing 45 degrees off
    forward (the long axis was turned so), the jaws open, the TCP the grasp's distance from the lower end up."""
    instr, objs = TASKS["upright"]
    task = match_task(instr)
    plan = task.build(SceneView(scene(objs)), instr, task.defaults)
    prop = plan.proposal("optimize")
    OptimizeProposalSetWire.model_validate({"action_proposals": [prop]})
    acts = parse_proposals({"action_proposals": [prop]}).action_proposals[0].action_sequence
    wps = action_to_waypoints(acts, START, workspace=WorkspaceLimits(**WS))
    release = next(i for i, w in enumerate(wps) if w.gripper_width_m >= 0.1 and i > 5)
    approach = geo.quat_to_matrix(np.asarray(wps[release].pose.quat_wxyz))[:, 2]
    np.testing.assert_allclose([approach[0], abs(approach[1]), approach[2]], [0.7071, 0.7071, 0.0], atol=1e-3)
    shift = task.defaults["shift"] * 0.24
    assert wps[release].pose.position[2] == pytest.approx(0.12 + shift + task.defaults["drop"], abs=1e-3)


def test_a_qualifier_picks_one_of_two_look_alikes():
    """ "the black bowl between the plate and the ramekin": of two black bowls, the one nearer their midpoint."""
    objs = {
        "black_bowl": obj([0.4, 0.2, 0.03], [0.1, 0.1, 0.06], shape="bowl"),
        "black_bowl_1": obj([0.5, -0.05, 0.03], [0.1, 0.1, 0.06], shape="bowl"),
        "plate": obj([0.5, -0.2, 0.01], [0.15, 0.15, 0.02]),
        "ramekin": obj([0.5, 0.1, 0.02], [0.06, 0.06, 0.04], shape="cylinder"),
    }
    g = parse("pick up the black bowl between the plate and the ramekin and place it on the plate")
    view = SceneView(scene(objs))
    assert resolve(view, g.object) == "black_bowl_1"
    assert resolve(view, g.support, exclude=["black_bowl_1"]) == "plate"


def test_a_box_grasp_turns_the_smaller_way_and_a_round_one_not_at_all():
    """A box yawed 30 degrees: the jaws (along y) turn by -60 to close across its x size or +30 across its y size,
    so +30; a cylinder keeps the gripper's yaw."""
    view = SceneView(scene({"box": obj([0.5, 0, 0.02], [0.04, 0.04, 0.04], yaw=math.radians(30)),
                            "can": obj([0.4, 0, 0.05], [0.06, 0.06, 0.1], shape="cylinder")}))  # fmt: skip
    assert top_grasp(view, "box", 0.02).turn_deg == pytest.approx(30.0)
    assert top_grasp(view, "can", 0.02).turn_deg == 0.0


def test_a_route_goes_round_a_wall_and_straight_when_nothing_is_in_the_way():
    """A 24 cm wall across the straight line: the route bends round its end, clear of it; without it, straight."""
    wall = obj([0.55, -0.05, 0.06], [0.24, 0.02, 0.12], yaw=math.pi / 2)
    view = SceneView(scene({"puck": obj([0.45, 0.0, 0.02], [0.04, 0.04, 0.04], shape="cylinder"), "wall": wall}))
    path = route(view, [0.45, 0.0], [0.65, 0.0], 0.035, exclude=["puck"])
    assert len(path) >= 2 and all(p[1] > 0.07 + 0.03 for p in path[:-1])
    np.testing.assert_allclose(path[-1], [0.65, 0.0])
    assert len(route(view, [0.45, 0.2], [0.65, 0.2], 0.035, exclude=["puck"])) == 1


def test_the_example_world_plans_and_succeeds_with_the_offline_stand_in(tmp_path):
    """`simpact demo --world example:push` with the default backend: the whole loop on the example world (a
    development seed, K = 4), judged done and the world's own verdict a success."""
    from simpact.planning.config import PlannerConfig
    from simpact.planning.replan import ReplanConfig, plan_and_execute
    from simpact.worlds.example import ExampleWorld

    cfg = ReplanConfig(
        max_attempts=1, planner=PlannerConfig(k=4, k_max=5, workers=0, record={"width": 160, "height": 120})
    )
    with ExampleWorld(seed=3) as world:
        r = plan_and_execute(world, OfflineBackend(), cfg, run_dir=tmp_path)
    assert r.world_success and r.done


def test_a_tall_object_is_grasped_as_deep_as_the_fingers_reach_with_the_palm_clear_of_its_top():
    """A 14 cm can, half its height below the top would put the palm (4 cm above the TCP in the tool context)
    into it: the TCP stays 1 cm less than the palm's height below the top; a 4 cm cube keeps its depth."""
    from simpact.offline.strategies.generic import grasp_z
    from simpact.planning.context import tool_context

    can = obj([0.5, 0.0, 0.07], [0.06, 0.06, 0.14], shape="cylinder")
    sc = scene({"can": can, "cube": CUBE})
    sc["gripper"]["tool"] = tool_context("fingers")
    view = SceneView(sc)
    palm = sc["gripper"]["tool"]["palm"]["bottom_above_tcp"]
    assert grasp_z(view, "can", 0.5) == pytest.approx(0.14 - palm + 0.01)
    assert grasp_z(view, "cube", 0.5) == pytest.approx(0.02)


def test_a_bowl_wider_than_the_jaws_open_is_pinched_by_its_wall_and_carried_by_where_it_is_held():
    """A 16 cm bowl does not fit a 10 cm opening: the fingers straddle its wall on the hand's side along the jaw
    axis (+y here), 1.5 cm below the rim, and the place puts the bowl's centre (not the hand) over the plate."""
    bowl = obj([0.5, -0.1, 0.03], [0.16, 0.16, 0.06], shape="bowl")  # the hand starts at y = 0
    plate = obj([0.5, 0.25, 0.01], [0.2, 0.2, 0.02], shape="cylinder")
    instr = "pick up the black bowl and place it on the plate"
    task = match_task(instr)
    plan = task.build(SceneView(scene({"black_bowl": bowl, "plate": plate})), instr, task.defaults)
    steps = {st.why: st for st in plan.steps}
    pinch, release = steps["pinch the wall"], steps["let go"]
    held = pinch.p - np.array([0.5, -0.1, 0.0])
    assert held[:2] == pytest.approx([0.0, 0.08 - 0.003], abs=1e-6)  # the wall nearer the hand's start
    assert pinch.p[2] == pytest.approx(0.06 - 0.015) and pinch.width == 0.0
    assert release.p[:2] - held[:2] == pytest.approx([0.5, 0.25], abs=1e-6)  # the bowl's centre over the plate
