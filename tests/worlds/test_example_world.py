"""The minimal example world (docs/worlds.md) runs the whole loop with its table top at z = 0.8 m, and a world
that faults or raises mid-execution ends the loop with a reported fault, never a crash or another motion."""

from __future__ import annotations

import json

import numpy as np
import pytest

from simpact.planning import PlannerConfig
from simpact.planning.replan import ReplanConfig, plan_and_execute
from simpact.vlm.protocol import VLMReply, VLMRequest
from simpact.worlds import World, registry
from simpact.worlds.example import ExampleWorld


class PushForward:
    """A fake VLM: push the red box 10 cm forward at a third of its height (the context's table frame), and
    judge by the measured displacement; counts every call by role."""

    name, model = "pushforward", "fake-1"

    def __init__(self):
        self.calls: dict[str, int] = {}

    def complete(self, request: VLMRequest) -> VLMReply:
        self.calls[request.role] = self.calls.get(request.role, 0) + 1
        ctx = request.context
        if request.role in ("sample", "optimize"):
            g, o = ctx["scene"]["gripper"]["position"], ctx["scene"]["objects"]["red_box"]
            x0 = o["position"][0] - o["size"][0] / 2 - 0.04
            z = o["size"][2] / 3
            acts = [
                {"type": "GRASP", "width": 0.0},
                {"type": "MOVE", "delta_x": x0 - g[0], "delta_y": o["position"][1] - g[1], "delta_z": 0.0},
                {"type": "DESCEND", "delta_z": g[2] - z},
                {"type": "PUSH", "delta_x": 0.14, "delta_y": 0.0},
                {"type": "LIFT", "delta_z": 0.1},
            ]
            if request.role == "optimize":
                acts = [{"type": "gripper_control", "width": 0.0}] + [
                    {
                        "type": "move",
                        "delta_x": a.get("delta_x", 0.0),
                        "delta_y": a.get("delta_y", 0.0),
                        "delta_z": (-1 if a["type"] == "DESCEND" else 1) * a.get("delta_z", 0.0),
                    }
                    for a in acts[1:]
                ]
            n = ctx.get("n_proposals", 1)
            text = json.dumps({"action_proposals": [{"description": "push forward", "action_sequence": acts}] * n})
        elif request.role == "judge":
            out = ctx["outcome"]
            dx = out["final"]["objects"]["red_box"]["position"][0] - out["initial"]["objects"]["red_box"]["position"][0]
            text = json.dumps({"reasoning": f"moved {dx:.3f} m", "success": dx > 0.05, "score": min(1.0, dx / 0.1)})
        else:
            raise AssertionError(f"unexpected role {request.role}")
        return VLMReply(text=text, model=self.model)


CFG = ReplanConfig(
    max_attempts=2,
    planner=PlannerConfig(k=2, k_max=3, workers=0, perceive_with_vlm=False, record={"width": 160, "height": 120}),
)


def test_the_example_world_is_a_world_and_is_registered():
    """`--world example:push` builds it through the registry; it satisfies the World protocol."""
    w = registry.make("example:push", seed=1)
    try:
        assert isinstance(w, World) and "example" in registry.names() and "lab" in registry.names()
    finally:
        w.close()


def test_the_whole_loop_runs_on_a_world_whose_table_top_is_at_eighty_centimetres(tmp_path):
    """Perceived, planned in the table frame, executed in the world frame: the box moves forward, the world's
    own verdict agrees, and the run records the measured table height."""
    vlm = PushForward()
    with ExampleWorld(seed=3, table_height_m=0.8) as world:
        r = plan_and_execute(world, vlm, CFG, run_dir=tmp_path)
    assert r.world_success and r.done
    frame = json.loads((tmp_path / "attempt_1" / "frame.json").read_text())
    assert abs(frame["table_origin_world_m"][2] - 0.8) < 0.002
    plan = json.loads((tmp_path / "attempt_1" / "plan.json").read_text())
    z_world = [w["position"][2] for w in plan["waypoints"]]
    z_table = [w["position"][2] for w in plan["waypoints_table"]]
    np.testing.assert_allclose(np.array(z_world) - np.array(z_table), 0.8, atol=0.002)


class Faulty(ExampleWorld):
    """Raises (or reports a fault) on its first execute; counts every execute call."""

    def __init__(self, mode: str, **kw):
        super().__init__(**kw)
        self.mode, self.executed = mode, 0

    def execute(self, waypoints):
        self.executed += 1
        if self.mode == "raise":
            raise RuntimeError("reflex: joint velocity limit")
        ex = super().execute(waypoints)
        from dataclasses import replace

        return replace(ex, failure="robot error: cartesian reflex")


@pytest.mark.parametrize("mode", ["raise", "fault"])
def test_a_world_that_raises_or_faults_mid_execution_ends_the_loop_with_a_reported_fault(mode, tmp_path):
    """No crash, no judge, no replan, no second motion: the attempt's note says what the world said."""
    with Faulty(mode, seed=3, table_height_m=0.8) as world:
        r = plan_and_execute(world, PushForward(), CFG, run_dir=tmp_path)
    assert world.executed == 1 and len(r.attempts) == 1 and r.attempts[0].judge is None
    assert r.attempts[0].note.startswith("execution failed:")
    assert "reflex" in r.attempts[0].note


def test_a_waypoint_a_world_cannot_reach_is_a_fault_not_a_motion():
    """The example world refuses a waypoint outside its workspace before moving, as docs/worlds.md requires."""
    from simpact.core.types import Pose, Waypoint

    with ExampleWorld(seed=0, table_height_m=0.8) as world:
        far = Waypoint(
            pose=Pose(position=(1.5, 0.0, 1.0), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), gripper_width_m=0.0, duration_s=1.0
        )
        ex = world.execute([far])
    assert ex.failure is not None and "outside the workspace" in ex.failure
