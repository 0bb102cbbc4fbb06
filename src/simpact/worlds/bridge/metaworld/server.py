"""Meta-World bridge server: runs inside Meta-World's own virtual environment (MuJoCo 3.3, its numpy).

Speaks the bridge's wire (``../wire.py``): one JSON request per line on stdin, one JSON reply per line on stdout,
arrays as base64 ``.npy``. It imports nothing from simpact (simpact needs MuJoCo 4), only numpy, gymnasium,
metaworld and mujoco, and ``wire.py`` by path, so it is run by path: ``<venv>/bin/python metaworld/server.py``.

Conventions it reports in (the observation format's): world frame = Meta-World's (the Sawyer base at the
origin, z up, the table top at z = 0, the robot facing +y); camera T_world_cam with OpenCV axes; depth in metres.
Meta-World's cameras are rolled 180 degrees, so each image is turned right way up and the camera's x and y axes
flipped with it. The TCP is Meta-World's ``tcp_center`` (between the pads), its orientation the fixed top-down
one with the jaws closing along world y. Control: absolute TCP waypoints tracked through the benchmark's own
mocap action (a position step of at most ``action_scale`` = 1 cm per control step, 80 steps a second) and its
gripper action (-1 open, +1 closed).
"""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

# This folder's parent holds wire.py (numpy only); loaded by path, since bridge/ on sys.path would let this
# folder shadow the benchmark's own package of the same name.
_spec = importlib.util.spec_from_file_location("simpact_bridge_wire", Path(__file__).resolve().parents[1] / "wire.py")
wire = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wire)
_PROTOCOL_OUT = wire.protocol_stdout()

import numpy as np  # noqa: E402

encode = wire.encode
OPEN_WIDTH_M = 0.1  # simpact's fully open width; Meta-World's pads open to about 0.094 m

# The objects each task's verdict depends on (Meta-World body names), and which are fixed obstacles.
TASKS = {
    "push": {"env": "push-v3", "objects": ["obj"], "fixed": []},
    "push-wall": {"env": "push-wall-v3", "objects": ["obj"], "fixed": ["wall"]},
    "sweep-into": {"env": "sweep-into-v3", "objects": ["obj"], "fixed": []},
    "pick-place": {"env": "pick-place-v3", "objects": ["obj"], "fixed": []},
}
SHAPES = {2: "sphere", 3: "capsule", 5: "cylinder", 6: "box"}


def quat_from_matrix(R: np.ndarray) -> list[float]:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return [float(v) for v in q]


class MetaWorldServer:
    def __init__(self) -> None:
        self.env = None
        self.renderer = None

    # --- ops -------------------------------------------------------------------------------------------
    def hello(self, _req):
        import metaworld
        import mujoco

        return {
            "benchmark": "metaworld",
            "version": getattr(metaworld, "__version__", "3.1.1"),
            "mujoco": mujoco.__version__,
            "protocol": wire.PROTOCOL_VERSION,
            "tasks": sorted(TASKS),
        }

    def reset(self, req):
        import gymnasium as gym
        import metaworld  # noqa: F401 - registers the Meta-World/ environments
        import mujoco

        task = req["task"]
        if task not in TASKS:
            raise ValueError(f"unknown Meta-World task {task!r}; tasks: {', '.join(sorted(TASKS))}")
        self.close_env()
        self.spec = TASKS[task]
        self.seed = int(req.get("seed", 0))
        self.camera = req.get("camera", "corner4")
        self.width, self.height = int(req.get("width", 640)), int(req.get("height", 480))
        self.env = gym.make("Meta-World/MT1", env_name=self.spec["env"], seed=self.seed)
        self.env.reset(seed=self.seed)
        u = self.env.unwrapped
        u.max_path_length = 10**9  # simpact counts steps itself and reports them against the 500-step episode
        for _ in range(40):  # let the object settle onto the table before the first observation
            self._step(np.array([0.0, 0.0, 0.0, -1.0]))
        self.steps = 0
        self.ever_success = False
        # The hand is welded to the mocap body at a fixed offset from the TCP: measured at rest, once.
        self.tcp_to_mocap = np.asarray(u.data.mocap_pos[0] - u.tcp_center, float)
        self.renderer = mujoco.Renderer(u.model, self.height, self.width)
        self.opt = mujoco.MjvOption()
        self.opt.sitegroup[:] = 0  # goal markers are not part of the scene: the instruction says where to go
        return {
            "goal_m": [float(v) for v in u._target_pos],
            "objects": self.objects({})["objects"],
            "tcp_m": [float(v) for v in u.tcp_center],
            "dt_s": float(u.dt),
            "max_steps": 500,
            "tcp_to_mocap_m": self.tcp_to_mocap.tolist(),
            "workspace": {"low": [float(v) for v in u.mocap_low], "high": [float(v) for v in u.mocap_high]},
        }

    def observe(self, _req):
        import mujoco

        u = self.env.unwrapped
        m, d = u.model, u.data
        cam = m.camera(self.camera).id
        self.renderer.update_scene(d, camera=cam, scene_option=self.opt)
        self.renderer.disable_depth_rendering()
        rgb = self.renderer.render().copy()
        self.renderer.enable_depth_rendering()
        self.renderer.update_scene(d, camera=cam, scene_option=self.opt)
        depth = self.renderer.render().astype(np.float32).copy()
        self.renderer.disable_depth_rendering()
        # Meta-World's cameras are rolled 180 degrees: turn the image right way up, flip the camera's x and y.
        rgb, depth = rgb[::-1, ::-1].copy(), depth[::-1, ::-1].copy()
        depth[depth >= 0.99 * m.vis.map.zfar * m.stat.extent] = 0.0
        R_cv = d.cam_xmat[cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0]) @ np.diag([-1.0, -1.0, 1.0])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_cv, d.cam_xpos[cam]
        f = self.height / 2 / math.tan(math.radians(m.cam_fovy[cam]) / 2)
        mujoco.mj_forward(m, d)
        return {
            "rgb": encode(rgb),
            "depth_m": encode(depth),
            "K": [[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1]],
            "T_world_cam": T.tolist(),
            "camera": self.camera,
            "tcp_m": [float(v) for v in u.tcp_center],
            "width_m": self.width_m(),
            "tcp_quat_wxyz": [0.0, 1.0, 0.0, 0.0],
            "steps": self.steps,
        }

    def objects(self, _req):
        """Ground truth (never shown to the planner): each task object's pose, shape and full size in metres."""
        u = self.env.unwrapped
        m, d = u.model, u.data
        out = []
        for name in self.spec["objects"] + self.spec["fixed"]:
            b = m.body(name).id
            geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_contype[g]]
            geoms = geoms or [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
            g = geoms[0]
            shape = SHAPES.get(int(m.geom_type[g]), "mesh")
            s = m.geom_size[g]
            size = {"box": 2 * s, "cylinder": [2 * s[0], 2 * s[0], 2 * s[1]], "sphere": [2 * s[0]] * 3}.get(
                shape, 2 * m.geom_rbound[g] * np.ones(3)
            )
            out.append(
                {
                    "name": name,
                    "fixed": name in self.spec["fixed"],
                    "shape": shape,
                    "position_m": [float(v) for v in d.geom_xpos[g]],
                    "quat_wxyz": quat_from_matrix(d.geom_xmat[g].reshape(3, 3)),
                    "size_m": [float(v) for v in size],
                    "rgba": [float(v) for v in m.geom_rgba[g]],
                }
            )
        return {"objects": out}

    def execute(self, req):
        """Track absolute TCP waypoints; stop at the first fault and say why."""
        u = self.env.unwrapped
        lo, hi = np.asarray(u.mocap_low), np.asarray(u.mocap_high)
        wps = req["waypoints"]
        for i, w in enumerate(wps):
            p = np.asarray(w["position"], float)
            q = np.asarray(w["quat_wxyz"], float)
            # The Sawyer here holds one orientation: top-down with the jaws along world y (either sign).
            tilt = math.degrees(math.acos(min(1.0, abs(float(q @ np.array([0.0, 1.0, 0.0, 0.0]))))) * 2)
            yaw_flip = math.degrees(math.acos(min(1.0, abs(float(q @ np.array([0.0, 0.0, 1.0, 0.0]))))) * 2)
            if min(tilt, yaw_flip) > 10.0:
                return self._fault(
                    f"waypoint {i}: Meta-World's gripper cannot rotate (it holds a top-down "
                    f"orientation, jaws along world y); this one is {min(tilt, yaw_flip):.0f} deg away"
                )
            mocap = p + self.tcp_to_mocap
            if np.any(mocap < lo - 1e-6) or np.any(mocap > hi + 1e-6):
                return self._fault(
                    f"waypoint {i} at {np.round(p, 3).tolist()} is outside Meta-World's hand space "
                    f"(mocap {lo.round(3).tolist()} to {hi.round(3).tolist()})"
                )
        contacts: dict[str, bool] = {}
        start = u.data.mocap_pos[0].copy()
        for w in wps:
            target = np.asarray(w["position"], float) + self.tcp_to_mocap
            grip = float(np.clip(1.0 - 2.0 * float(w["gripper_width_m"]) / OPEN_WIDTH_M, -1.0, 1.0))
            dist = float(np.linalg.norm(target - start))
            n = max(1, int(math.ceil(float(w["duration_s"]) / u.dt)), int(math.ceil(dist / (0.8 * u.action_scale))))
            for k in range(1, n + 1):
                self._track(start + (target - start) * k / n, grip, contacts)
            for _ in range(60):  # settle on the waypoint (the weld lags the mocap)
                if np.linalg.norm(u.tcp_center + self.tcp_to_mocap - target) < 0.002:
                    break
                self._track(target, grip, contacts)
            start = target
            if not np.all(np.isfinite(u.data.qpos)):
                return self._fault("Meta-World's simulation diverged")
        return {"failure": None, "steps": self.steps, "contacts": contacts, **self.verdict({})}

    def verdict(self, _req):
        u = self.env.unwrapped
        obs = u._get_obs()
        _, info = u.evaluate_state(obs, np.zeros(4))
        ok = bool(info["success"])
        metrics = {k: float(v) for k, v in info.items() if isinstance(v, (int, float, np.floating, bool))}
        metrics.update(steps=self.steps, within_episode=self.steps <= 500, ever_success=self.ever_success)
        return {"success": ok, "metrics": metrics}

    def close(self, _req):
        self.close_env()
        return {}

    # --- helpers ---------------------------------------------------------------------------------------
    def width_m(self) -> float:
        u = self.env.unwrapped
        return float(np.linalg.norm(u.data.body("leftpad").xpos - u.data.body("rightpad").xpos))

    def _step(self, action):
        u = self.env.unwrapped
        u.set_xyz_action(action[:3])
        u.do_simulation([action[-1], -action[-1]], n_frames=u.frame_skip)

    def _track(self, mocap_target, grip, contacts):
        u = self.env.unwrapped
        a = np.clip((mocap_target - u.data.mocap_pos[0]) / u.action_scale, -1.0, 1.0)
        self._step(np.array([*a, grip]))
        self.steps += 1
        d, m = u.data, u.model
        obj_ids = {m.body(n).id: n for n in self.spec["objects"] + self.spec["fixed"]}
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            for a_, b_ in ((b1, b2), (b2, b1)):
                if a_ in obj_ids:
                    other = m.body(b_).name
                    kind = "gripper" if other in ("rightpad", "leftpad", "rightclaw", "leftclaw", "hand") else other
                    contacts[f"{kind}|{obj_ids[a_]}"] = True
        if self.steps % 10 == 0 and self.verdict_fast():
            self.ever_success = True

    def verdict_fast(self) -> bool:
        u = self.env.unwrapped
        _, info = u.evaluate_state(u._get_obs(), np.zeros(4))
        return bool(info["success"])

    def _fault(self, why):
        return {"failure": why, "steps": self.steps, "contacts": {}, **self.verdict({})}

    def close_env(self):
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        if self.env is not None:
            self.env.close()
            self.env = None


def ops(server: MetaWorldServer) -> dict:
    """The operations a client may call: the protocol's, never a helper."""
    return {
        name: getattr(server, name) for name in ("hello", "reset", "observe", "objects", "execute", "verdict", "close")
    }


if __name__ == "__main__":
    wire.serve(ops(MetaWorldServer()), _PROTOCOL_OUT)
