"""ManiSkill 3 bridge server: runs inside ManiSkill's own virtual environment (mani-skill 3.0.1, SAPIEN 3, torch).

Speaks the bridge's wire (``../wire.py``): one JSON request per line on stdin, one JSON reply per line on stdout,
arrays as base64 ``.npy``. It imports nothing from simpact, only numpy, torch, gymnasium, mani_skill and sapien,
and ``wire.py`` by path, so it is run by path: ``<venv>/bin/python maniskill/server.py``. Rendering on the CPU needs
a Vulkan driver (lavapipe); the client passes its environment (``VK_ICD_FILENAMES`` ...) to this process.

Conventions it reports in (the observation format's): world frame = ManiSkill's (z up, the table top at z = 0, the
Panda's base at x = -0.615 facing +x); camera T_world_cam with OpenCV axes (the inverse of ManiSkill's
``extrinsic_cv``); depth in metres, 0 where missing. ManiSkill's minimal shader writes depth as whole millimetres
truncated towards the camera, so half a millimetre is added back. The TCP is ManiSkill's ``panda_hand_tcp`` link
(between the finger pads); its axes already are simpact's (z the approach, y the jaws' opening direction: the
top-down pose with the jaws along world y is (w, x, y, z) = (0, 1, 0, 0)), so no fixed rotation is applied.
Control: ``pd_ee_pose``, absolute TCP poses in the robot base frame (position + XYZ Euler angles) solved by
ManiSkill's IK at the control frequency (20 Hz), interpolated along each waypoint's duration; the gripper is a
per-finger joint target from -0.01 m (squeeze) to 0.04 m (fully open, 8 cm between the pads).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

# This folder's parent holds wire.py (numpy only); loaded by path, since bridge/ on sys.path would let this
# folder shadow the benchmark's own package of the same name.
_spec = importlib.util.spec_from_file_location("simpact_bridge_wire", Path(__file__).resolve().parents[1] / "wire.py")
wire = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wire)
_PROTOCOL_OUT = wire.protocol_stdout()

import numpy as np  # noqa: E402

encode = wire.encode
OPEN_WIDTH_M = 0.1  # simpact's fully open width; the Panda's pads open to 0.08 m
CLOSED_BELOW_M = 0.002  # a commanded width at or below this squeezes (ManiSkill's own "closed": -0.01 m a finger)
MAX_STEP_M = 0.025  # per control step (0.5 m/s at 20 Hz): a faster waypoint is stretched over more steps
MAX_STEP_RAD = math.radians(10.0)
SETTLE_STEPS = 25  # at most 1.25 s on each waypoint after its segment
SETTLE_POS_M, SETTLE_ROT_RAD, SETTLE_FINGER_M = 0.002, math.radians(1.0), 2e-4
DEPTH_BIAS_M = 0.0005  # centre of the truncated millimetre bin
GRIPPER_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger")

# Each task: the env attributes of the objects its verdict depends on, and its goal marker (hidden from the camera).
TASKS = {
    "PushCube-v1": {"objects": ["obj"], "goal": "goal_region"},
    "PullCube-v1": {"objects": ["obj"], "goal": "goal_region"},
    "PickCube-v1": {"objects": ["cube"], "goal": "goal_site"},
    "StackCube-v1": {"objects": ["cubeA", "cubeB"], "goal": None},
    "LiftPegUpright-v1": {"objects": ["peg"], "goal": None},
}
CAMERAS = ("render_camera", "base_camera")


def floats(t) -> list[float]:
    """A batched torch tensor (1, ...) or array as a flat list of floats."""
    a = t.detach().cpu().numpy() if hasattr(t, "detach") else np.asarray(t)
    return [float(v) for v in np.asarray(a, float).reshape(-1)]


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(a, b)))))


def slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + t * (b - a)
        return q / np.linalg.norm(q)
    th = math.acos(d)
    return (math.sin((1 - t) * th) * a + math.sin(t * th) * b) / math.sin(th)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class ManiSkillServer:
    def __init__(self) -> None:
        self.env = None
        self.key = None

    # --- ops -------------------------------------------------------------------------------------------
    def hello(self, _req):
        import mani_skill
        import sapien
        import torch

        return {
            "benchmark": "maniskill",
            "version": mani_skill.__version__,
            "sapien": sapien.__version__,
            "torch": torch.__version__,
            "protocol": wire.PROTOCOL_VERSION,
            "tasks": sorted(TASKS),
            "cameras": list(CAMERAS),
        }

    def reset(self, req):
        import gymnasium as gym
        import mani_skill.envs  # noqa: F401 - registers the ManiSkill environments

        task = req["task"]
        if task not in TASKS:
            raise ValueError(f"unknown ManiSkill task {task!r}; tasks: {', '.join(sorted(TASKS))}")
        camera = req.get("camera", "render_camera")
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; cameras: {', '.join(CAMERAS)}")
        width, height = int(req.get("width", 512)), int(req.get("height", 512))
        key = (task, camera, width, height)
        if key != self.key:  # building an env (and lavapipe's first frame) costs seconds: reuse it across seeds
            self.close_env()
            res = dict(width=width, height=height, shader_pack="minimal")
            cams = (
                {"sensor_configs": {"base_camera": res}}
                if camera == "base_camera"
                else {"human_render_camera_configs": {"render_camera": res}}
            )
            self.env = gym.make(
                task, obs_mode="rgb+depth", control_mode="pd_ee_pose", sim_backend="cpu", robot_uids="panda", **cams
            )
            self.key = key
        self.spec, self.task, self.camera = TASKS[task], task, camera
        self.seed = int(req.get("seed", 0))
        self.env.reset(seed=self.seed)
        u = self.env.unwrapped
        goal = getattr(u, self.spec["goal"]) if self.spec["goal"] else None
        if goal is not None and not req.get("show_goal", False):
            goal.hide_visual()  # the instruction says where the goal is; the benchmark's marker is not shown
        arm = u.agent.controller.controllers["arm"]
        self.arm, self.gripper = arm, u.agent.controller.controllers["gripper"]
        self.cmd_p, self.cmd_q = self._tcp()
        self.cmd_w = self.width_m()
        self.steps, self.ever_success = 0, False
        for _ in range(5):  # hold the start pose while anything placed at reset settles
            if not self._control(self.cmd_p, self.cmd_q, self.cmd_w, {}):
                raise RuntimeError("ManiSkill's IK found no solution for the start pose")
        self.steps, self.ever_success = 0, False
        spec = getattr(self.env, "spec", None)
        return {
            "goal_m": floats(goal.pose.p) if goal is not None else None,
            "objects": self.objects({})["objects"],
            "tcp_m": self.cmd_p.tolist(),
            "base": self._base(),
            "dt_s": 1.0 / u.control_freq,
            "control_hz": u.control_freq,
            "sim_hz": u.sim_freq,
            "max_steps": int(spec.max_episode_steps) if spec and spec.max_episode_steps else None,
            "task_params": self._task_params(),
            "table_top_z_m": self._table_top_z(),
        }

    def observe(self, _req):
        u = self.env.unwrapped
        if self.camera in u.scene.sensors:
            cam = u.scene.sensors[self.camera]
            u.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        else:
            cam = u.scene.human_render_cameras[self.camera]
            u.scene.update_render(update_sensors=False, update_human_render_cameras=True)
        cam.capture()
        img = cam.get_obs(rgb=True, depth=True, position=False, segmentation=False)
        params = cam.get_params()
        rgb = img["rgb"][0].cpu().numpy().astype(np.uint8)
        depth_mm = img["depth"][0, ..., 0].cpu().numpy().astype(np.float32)
        depth = np.where(depth_mm > 0, depth_mm / 1000.0 + DEPTH_BIAS_M, 0.0).astype(np.float32)
        E = np.eye(4)
        E[:3] = params["extrinsic_cv"][0].cpu().numpy()  # world -> camera, OpenCV axes
        p, q = self._tcp()
        pads = [floats(self._link(n).pose.p) for n in ("panda_leftfinger_pad", "panda_rightfinger_pad")]
        return {
            "rgb": encode(rgb),
            "depth_m": encode(depth),
            "K": params["intrinsic_cv"][0].cpu().numpy().tolist(),
            "T_world_cam": np.linalg.inv(E).tolist(),
            "camera": self.camera,
            "tcp_m": p.tolist(),
            "tcp_quat_wxyz": q.tolist(),
            "width_m": self.width_m(),
            "fingertips_m": pads,
            "base": self._base(),
            "steps": self.steps,
        }

    def objects(self, _req):
        """Ground truth (never shown to the planner): each task object's pose, shape and full size in metres."""
        import sapien

        u = self.env.unwrapped
        out = []
        for attr in self.spec["objects"]:
            actor = getattr(u, attr)
            ent = actor._objs[0]
            body = ent.find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
            sh = body.get_collision_shapes()[0]
            kind = type(sh).__name__.replace("PhysxCollisionShape", "").lower()
            if kind == "box":
                size = 2 * np.asarray(sh.half_size, float)
            elif kind == "sphere":
                size = np.full(3, 2 * sh.radius)
            elif kind in ("capsule", "cylinder"):  # PhysX's axis is x
                size = np.array(
                    [2 * sh.half_length + (2 * sh.radius if kind == "capsule" else 0), 2 * sh.radius, 2 * sh.radius]
                )
            else:
                kind, size = "mesh", np.zeros(3)
            pose = ent.pose * sh.local_pose
            render = ent.find_component_by_type(sapien.render.RenderBodyComponent)
            rgba = [float(v) for v in render.render_shapes[0].material.base_color] if render else None
            out.append(
                {
                    "name": actor.name,
                    "fixed": False,
                    "shape": kind,
                    "position_m": floats(pose.p),
                    "quat_wxyz": floats(pose.q),
                    "size_m": [float(v) for v in size],
                    "rgba": rgba,
                }
            )
        return {"objects": out}

    def execute(self, req):
        """Track absolute TCP waypoints (world frame); stop at the first fault and say why."""
        wps = req["waypoints"]
        for i, w in enumerate(wps):
            p, q = np.asarray(w["position"], float), np.asarray(w["quat_wxyz"], float)
            if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
                return self._fault(f"waypoint {i}: position and quat_wxyz must be 3 and 4 finite numbers")
            if abs(np.linalg.norm(q) - 1.0) > 1e-3:
                return self._fault(f"waypoint {i}: quat_wxyz is not a unit quaternion (norm {np.linalg.norm(q):.4f})")
        u = self.env.unwrapped
        contacts: dict[str, bool] = {}
        worst = 0.0
        for i, w in enumerate(wps):
            p1, q1 = np.asarray(w["position"], float), np.asarray(w["quat_wxyz"], float)
            w1 = float(w["gripper_width_m"])
            p0, q0, w0 = self.cmd_p, self.cmd_q, self.cmd_w
            n = max(
                1,
                math.ceil(float(w["duration_s"]) * u.control_freq - 1e-9),
                math.ceil(np.linalg.norm(p1 - p0) / MAX_STEP_M),
                math.ceil(quat_angle(q0, q1) / MAX_STEP_RAD),
            )
            for k in range(1, n + 1):
                t = k / n
                if not self._control(p0 + (p1 - p0) * t, slerp(q0, q1, t), w0 + (w1 - w0) * t, contacts):
                    return self._fault(
                        f"waypoint {i}: ManiSkill's IK found no joint solution for the TCP at "
                        f"{np.round(p0 + (p1 - p0) * t, 3).tolist()} (out of the Panda's reach?)",
                        contacts,
                    )
                if not self._finite():
                    return self._fault("ManiSkill's simulation diverged (non-finite joint state)", contacts)
            last_w = math.inf
            for _ in range(SETTLE_STEPS):
                # the fingers' travel over a step, not their velocity: PhysX reports a velocity at the joint limit
                p, q, width = *self._tcp(), self.width_m()
                if (
                    np.linalg.norm(p - p1) < SETTLE_POS_M
                    and quat_angle(q, q1) < SETTLE_ROT_RAD
                    and abs(width - last_w) < SETTLE_FINGER_M
                ):
                    break
                last_w = width
                self._control(p1, q1, w1, contacts)
            worst = max(worst, float(np.linalg.norm(self._tcp()[0] - p1)))
        return {
            "failure": None,
            "steps": self.steps,
            "contacts": contacts,
            "tracking_error_m": worst,
            **self.verdict({}),
        }

    def verdict(self, _req):
        import torch

        u = self.env.unwrapped
        info = u.evaluate()
        ok = bool(info["success"].reshape(-1)[0])
        metrics = {}
        for k, v in info.items():
            if hasattr(v, "reshape") and v.numel() == 1:
                metrics[k] = bool(v.item()) if v.dtype == torch.bool else float(v.item())
        metrics.update(self._task_metrics())
        max_steps = self.env.spec.max_episode_steps if getattr(self.env, "spec", None) else None
        metrics.update(
            steps=self.steps,
            ever_success=self.ever_success or ok,
            within_episode=max_steps is None or self.steps <= max_steps,
        )
        return {"success": ok, "metrics": metrics}

    def close(self, _req):
        self.close_env()
        return {}

    # --- helpers ---------------------------------------------------------------------------------------
    def _link(self, name):
        return next(link for link in self.env.unwrapped.agent.robot.get_links() if link.name == name)

    def _tcp(self) -> tuple[np.ndarray, np.ndarray]:
        pose = self.env.unwrapped.agent.tcp.pose
        q = np.asarray(floats(pose.q))
        return np.asarray(floats(pose.p)), q / np.linalg.norm(q)

    def _base(self) -> dict:
        pose = self.env.unwrapped.agent.robot.pose
        return {"position": floats(pose.p), "quat_wxyz": floats(pose.q)}

    def width_m(self) -> float:
        """The distance between the pads' inner faces: the two finger joints' sum (each is a face's offset)."""
        return float(self.env.unwrapped.agent.robot.get_qpos()[0, -2:].sum().item())

    def _finite(self) -> bool:
        return bool(np.all(np.isfinite(self.env.unwrapped.agent.robot.get_qpos().cpu().numpy())))

    def _gripper_action(self, width_m: float) -> float:
        lo, hi = float(self.gripper.config.lower), float(self.gripper.config.upper)
        target = lo if width_m <= CLOSED_BELOW_M else min(max(width_m / 2, lo), hi)
        return 2.0 * (target - lo) / (hi - lo) - 1.0

    def _control(self, p_world, q_world, width_m, contacts) -> bool:
        """One control step towards a world-frame TCP pose; False if the IK found no solution."""
        import torch
        from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles

        u = self.env.unwrapped
        base = u.agent.robot.pose
        Rb = quat_to_matrix(np.asarray(floats(base.q)))
        pb = np.asarray(floats(base.p))
        R = Rb.T @ quat_to_matrix(np.asarray(q_world, float))
        p = Rb.T @ (np.asarray(p_world, float) - pb)
        euler = matrix_to_euler_angles(torch.tensor(R[None], dtype=torch.float64), "XYZ")[0].numpy()
        action = torch.tensor([[*p, *euler, self._gripper_action(width_m)]], dtype=torch.float32)
        u._step_action(action)  # physics only: observations are rendered on request, not every step
        self.steps += 1
        self.cmd_p, self.cmd_q, self.cmd_w = np.asarray(p_world, float), np.asarray(q_world, float), float(width_m)
        self._contacts(contacts)
        if bool(u.evaluate()["success"].reshape(-1)[0]):
            self.ever_success = True
        return self.arm._target_qpos is not self.arm._start_qpos  # ManiSkill keeps the start on an IK failure

    def _contacts(self, contacts) -> None:
        u = self.env.unwrapped
        names = {getattr(u, a).name for a in self.spec["objects"]}
        robot = {link.name for link in u.agent.robot.get_links()}
        for c in u.scene.px.get_contacts():
            if not any(np.linalg.norm(pt.impulse) > 0 for pt in c.points):
                continue
            ends = [
                b.entity.name.split("_", 1)[1] if b.entity.name.startswith("scene-") else b.entity.name
                for b in c.bodies
            ]
            for a, b in (ends, ends[::-1]):
                if a in names:
                    kind = "gripper" if b in GRIPPER_LINKS else "robot" if b in robot else b
                    contacts[f"{kind}|{a}"] = True

    def _table_top_z(self) -> float | None:
        """The highest point of the table's collision boxes: ManiSkill's own table height (ground truth)."""
        import sapien

        table = getattr(getattr(self.env.unwrapped, "table_scene", None), "table", None)
        if table is None:
            return None
        ent = table._objs[0]
        top = -np.inf
        for sh in ent.find_component_by_type(sapien.physx.PhysxRigidBaseComponent).get_collision_shapes():
            if hasattr(sh, "half_size"):
                T = (ent.pose * sh.local_pose).to_transformation_matrix()
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                top = max(top, float((corners * np.asarray(sh.half_size) @ T[:3, :3].T + T[:3, 3])[:, 2].max()))
        return top if np.isfinite(top) else None

    def _task_params(self) -> dict:
        u = self.env.unwrapped
        out = {}
        for k in ("goal_radius", "goal_thresh", "peg_half_length", "peg_half_width"):
            if hasattr(u, k):
                out[k] = float(getattr(u, k))
        if hasattr(u, "cube_half_size"):
            out["cube_half_size"] = floats(u.cube_half_size)[0]
        return out

    def _task_metrics(self) -> dict:
        u = self.env.unwrapped
        if self.task in ("PushCube-v1", "PullCube-v1"):
            d = np.asarray(floats(u.obj.pose.p))[:2] - np.asarray(floats(u.goal_region.pose.p))[:2]
            return {"cube_to_goal_m": float(np.linalg.norm(d)), "cube_z_m": floats(u.obj.pose.p)[2]}
        if self.task == "PickCube-v1":
            d = np.asarray(floats(u.cube.pose.p)) - np.asarray(floats(u.goal_site.pose.p))
            return {"cube_to_goal_m": float(np.linalg.norm(d))}
        if self.task == "StackCube-v1":
            off = np.asarray(floats(u.cubeA.pose.p)) - np.asarray(floats(u.cubeB.pose.p))
            return {"xy_offset_m": float(np.linalg.norm(off[:2])), "z_offset_m": float(off[2])}
        if self.task == "LiftPegUpright-v1":
            axis = quat_to_matrix(np.asarray(floats(u.peg.pose.q)))[:, 0]  # the peg's long axis
            return {
                "peg_z_m": floats(u.peg.pose.p)[2],
                "peg_tilt_deg": math.degrees(math.acos(min(1.0, abs(float(axis[2]))))),
            }
        return {}

    def _fault(self, why, contacts=None):
        return {
            "failure": why,
            "steps": self.steps,
            "contacts": contacts or {},
            "tracking_error_m": None,
            **self.verdict({}),
        }

    def close_env(self):
        if self.env is not None:
            self.env.close()
            self.env, self.key = None, None


def ops(server: ManiSkillServer) -> dict:
    """The operations a client may call: the protocol's, never a helper."""
    return {
        name: getattr(server, name) for name in ("hello", "reset", "observe", "objects", "execute", "verdict", "close")
    }


if __name__ == "__main__":
    wire.serve(ops(ManiSkillServer()), _PROTOCOL_OUT)
