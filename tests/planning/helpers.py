"""Shared pieces of the planning tests: the carton scene, an observation of it, and role-aware fake backends."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import GripperState
from simpact.vlm.protocol import VLMReply, VLMRequest

ROOT = Path(__file__).resolve().parents[2]
CARTON = ROOT / "examples" / "scenes" / "carton.json"
INSTRUCTION = "Push the white carton forward without toppling it."


def carton_scene() -> SceneSpec:
    return SceneSpec.load(CARTON)


def observation_of(scene: SceneSpec, instruction: str = INSTRUCTION) -> Observation:
    """A calibrated frame of ``scene``: the simulator's own RGB-D render from the scene camera."""
    from simpact.sim.mujoco import MujocoSimulator
    from simpact.sim.protocol import RecordOptions

    cam = scene.cameras[0]
    K = cam.intrinsics
    with MujocoSimulator(scene) as sim:
        sim.set_state(sim.initial_state())
        rgb = sim.screenshot(RecordOptions(width=K.width, height=K.height, camera=cam.name))
        depth = sim.renderer(K.width, K.height).depth(sim.data, cam.name)
    return Observation(
        rgb=rgb,
        depth_m=depth,
        camera=cam,
        instruction=instruction,
        gripper=GripperState(pose=scene.gripper.start, width_m=scene.gripper.start_width_m),
        workspace=scene.workspace,
    )


def push(height_drop: float, dx: float, desc: str = "push") -> dict:
    """A sampling proposal: close, descend by ``height_drop``, push forward by ``dx``, lift."""
    return {
        "description": desc,
        "action_sequence": [
            {"type": "GRASP", "width": 0.0},
            {"type": "DESCEND", "delta_z": height_drop},
            {"type": "PUSH", "delta_x": dx, "delta_y": 0.0},
            {"type": "LIFT", "delta_z": 0.1},
        ],
    }


def opt_push(height_drop: float, dx: float) -> dict:
    return {
        "description": "optimized push",
        "action_sequence": [
            {"type": "gripper_control", "width": 0.0},
            {"type": "move", "delta_z": -height_drop},
            {"type": "move", "delta_x": dx},
            {"type": "move", "delta_z": 0.1},
        ],
    }


class RoleBackend:
    """A fake VLM answering by role: ``handlers[role](request, n)`` returns reply text (n counts that role's
    calls). Records every request; ``fail_after`` raises ``exc`` at that call number (1-based), counting only
    ``fail_roles`` when given."""

    name = "fake"

    def __init__(
        self,
        handlers: dict[str, Callable[[VLMRequest, int], str]],
        *,
        model: str = "fake-1",
        fail_after: int | None = None,
        exc: BaseException | None = None,
        fail_roles: tuple[str, ...] | None = None,
    ):
        self.model = model
        self.handlers = handlers
        self.requests: list[VLMRequest] = []
        self.counts: dict[str, int] = {}
        self.fail_after, self.exc, self.fail_roles = fail_after, exc, fail_roles

    def complete(self, request: VLMRequest) -> VLMReply:
        counted = [q for q in self.requests if self.fail_roles is None or q.role in self.fail_roles]
        if (
            self.fail_after is not None
            and (self.fail_roles is None or request.role in self.fail_roles)
            and len(counted) + 1 >= self.fail_after
        ):
            raise self.exc or RuntimeError("killed")
        self.requests.append(request)
        n = self.counts.get(request.role, 0)
        self.counts[request.role] = n + 1
        return VLMReply(
            text=self.handlers[request.role](request, n),
            model=self.model,
            input_tokens=100,
            output_tokens=20,
            latency_s=0.0,
        )


def sampler(proposals_by_call: Callable[[int, int], list[dict]]) -> Callable[[VLMRequest, int], str]:
    return lambda req, n: json.dumps({"action_proposals": proposals_by_call(n, req.context["n_proposals"])})


def judge_from_state(max_tilt_deg: float = 15.0, min_dx: float = 0.08) -> Callable[[VLMRequest, int], str]:
    """A judge that measures the carton in the context's final state: moved forward and still upright."""
    from simpact.core.geometry import tilt_angle

    def f(req: VLMRequest, n: int) -> str:
        e = req.context["outcome"]  # exactly what the judge prompt shows
        o0 = e["initial"]["objects"]["white_carton"]
        o1 = e["final"]["objects"]["white_carton"]
        tilt = float(np.degrees(tilt_angle(np.array(o1["orientation"]))))
        dx = o1["position"][0] - o0["position"][0]
        ok = tilt < max_tilt_deg and dx > min_dx
        return json.dumps({"reasoning": f"dx={dx:.3f} tilt={tilt:.1f}", "success": ok, "score": 0.5 + 0.5 * ok})

    return f
