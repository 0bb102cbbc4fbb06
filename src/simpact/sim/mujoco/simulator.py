"""The MuJoCo rigid-body simulator behind the ``Simulator`` protocol."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from pydantic import Field

from simpact.core.scene import SceneSpec
from simpact.core.types import Frozen, Waypoint
from simpact.sim.mujoco.builder import compile_scene
from simpact.sim.mujoco.gl import mujoco
from simpact.sim.mujoco.render import OffscreenRenderer
from simpact.sim.protocol import ObjectSnapshot, RecordOptions, Rollout, Snapshot
from simpact.sim.trajectory import GripperTrajectory, sample_many

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class RigidSimConfig(Frozen):
    control_every: int = Field(
        4, ge=1, description="physics steps per gripper-target update (2 ms x 4: 125 Hz; the soft weld smooths it)"
    )
    settle_s: float = Field(0.5, ge=0, description="simulated time after the last waypoint before the final snapshot")
    initial_settle_s: float = Field(0.1, ge=0, description="settling of the scene as built, gripper held")
    check_every: int = Field(100, ge=1, description="steps between divergence checks (and saved last-good states)")
    max_object_speed_m_s: float = Field(8.0, gt=0)
    domain_margin_m: float = Field(1.0, gt=0, description="objects this far outside the workspace have flown off")


class MujocoSimulator:
    """Rigid objects, the table and a driven parallel-jaw gripper in MuJoCo."""

    name = "mujoco"

    def __init__(self, scene: SceneSpec, config: RigidSimConfig = RigidSimConfig()):
        self.scene, self.config = scene, config
        self.model, self.index = compile_scene(scene)
        self.data = mujoco.MjData(self.model)
        self._renderers: dict[tuple[int, int], OffscreenRenderer] = {}
        self._initial: np.ndarray | None = None
        ws = scene.workspace
        m = config.domain_margin_m
        self._lo = np.array([ws.x[0] - m, ws.y[0] - m, -m])
        self._hi = np.array([ws.x[1] + m, ws.y[1] + m, ws.z[1] + m])
        self._obj_qpos = [(n, a) for n, a in self.index.object_qpos.items() if a >= 0]

    # --- state -------------------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        s = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, s, _STATE)
        return s

    def set_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, np.asarray(state, float), _STATE)
        mujoco.mj_forward(self.model, self.data)

    def initial_state(self) -> np.ndarray:
        """The scene as built, settled for ``initial_settle_s`` with the gripper held at its start."""
        if self._initial is None:
            m, d, ix = self.model, self.data, self.index
            mujoco.mj_resetData(m, d)
            g = self.scene.gripper
            d.mocap_pos[ix.mocap], d.mocap_quat[ix.mocap] = g.start.position, g.start.quat_wxyz
            d.qpos[ix.finger_qpos[0]] = d.qpos[ix.finger_qpos[1]] = g.start_width_m / 2
            d.ctrl[list(ix.finger_act)] = g.start_width_m / 2
            mujoco.mj_forward(m, d)
            n = int(round(self.config.initial_settle_s / m.opt.timestep))
            if n:
                mujoco.mj_step(m, d, n)
            d.time = 0.0
            self._initial = self.get_state()
        return self._initial.copy()

    # --- observation ---------------------------------------------------------------------------------------
    def snapshot(self, waypoint_index: int, screenshot: np.ndarray | None = None) -> Snapshot:
        d, ix = self.data, self.index
        objects = {}
        for o in self.scene.objects:
            b = ix.object_body[o.name]
            objects[o.name] = ObjectSnapshot("rigid", d.xpos[b].copy(), d.xquat[b].copy())
        f = d.qpos[list(ix.finger_qpos)]
        return Snapshot(
            waypoint_index=waypoint_index,
            time_s=float(d.time),
            gripper_position_m=d.xpos[ix.hand_body].copy(),
            gripper_quat_wxyz=d.xquat[ix.hand_body].copy(),
            gripper_width_m=float(np.clip(f.sum(), 0.0, 0.1)),
            objects=objects,
            screenshot=screenshot,
        )

    def renderer(self, width: int, height: int) -> OffscreenRenderer:
        key = (width, height)
        if key not in self._renderers:
            self._renderers[key] = OffscreenRenderer(self.model, width, height)
        return self._renderers[key]

    def screenshot(self, record: RecordOptions) -> np.ndarray:
        cam = record.camera if record.camera is not None else 0
        return self.renderer(record.width, record.height).rgb(self.data, cam)

    # --- rollout -----------------------------------------------------------------------------------------
    def _diverged(self) -> str | None:
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return "simulation diverged: NaN or Inf in the state"
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0:
            return "simulation diverged: MuJoCo reported bad accelerations (unstable contacts or step too large)"
        for name, a in self._obj_qpos:
            p = d.qpos[a : a + 3]
            if np.any(p < self._lo) or np.any(p > self._hi):
                return f"object '{name}' left the workspace at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m"
            v = d.qvel[self.index.object_qvel[name] : self.index.object_qvel[name] + 3]
            speed = float(np.linalg.norm(v))
            if speed > self.config.max_object_speed_m_s:
                return f"object '{name}' moves at an absurd {speed:.1f} m/s (simulation blew up)"
        return None

    def _contact_bodies(self, pairs) -> list[tuple[str, set[int], set[int]]]:
        def ids(name: str) -> set[int]:
            if name == "*":
                return set(range(self.model.nbody))
            if name == "gripper":
                return {self.index.hand_body, self.index.hand_body + 1, self.index.hand_body + 2}
            b = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
            return {b} if b >= 0 else set()

        return [(f"{a}|{b}", ids(a), ids(b)) for a, b in pairs]

    def rollout(self, state, waypoints: Sequence[Waypoint], record: RecordOptions = RecordOptions()) -> Rollout:
        t_wall = time.perf_counter()
        m, d, ix, cfg = self.model, self.data, self.index, self.config
        self.set_state(state)
        d.time = 0.0
        d.warning.number[:] = 0
        pos0, quat0 = d.mocap_pos[ix.mocap].copy(), d.mocap_quat[ix.mocap].copy()
        from simpact.core.types import Pose

        width0 = float(d.ctrl[ix.finger_act[0]] * 2)
        traj = GripperTrajectory(Pose(position=tuple(pos0), quat_wxyz=tuple(quat0)), width0, list(waypoints))
        dt = m.opt.timestep
        ce = cfg.control_every
        total = traj.duration_s + cfg.settle_s
        n_ctrl = max(1, math.ceil(total / (dt * ce) - 1e-9))
        t_ctrl = (np.arange(n_ctrl) + 1) * dt * ce  # command for the interval ending at this time
        P, Q, W = sample_many(traj, t_ctrl)
        half_w = W / 2
        # Snapshot after the control interval that reaches each waypoint's end time (the last one after settling).
        snap_at = {int(np.searchsorted(t_ctrl, te - 1e-9)): i for i, te in enumerate(traj.end_times_s)}
        if len(waypoints):
            snap_at = {k: v for k, v in snap_at.items() if v != len(waypoints) - 1}
            snap_at[n_ctrl - 1] = len(waypoints) - 1
        frame_every = max(1, int(round(record.frames_every_s / (dt * ce)))) if record.frames_every_s else 0
        contacts = self._contact_bodies(record.contact_pairs)
        touched = {k: False for k, _, _ in contacts}
        geom_body = m.geom_bodyid
        check_every = max(1, cfg.check_every // ce)
        traj_rows: list[np.ndarray] = []
        frames: list[np.ndarray] = []
        initial = self.snapshot(-1, self.screenshot(record) if record.screenshots else None)
        snapshots: list[Snapshot] = []
        last_good = self.get_state()
        failure = None
        mocap_pos, mocap_quat, ctrl = d.mocap_pos, d.mocap_quat, d.ctrl
        mi, (a0, a1) = ix.mocap, ix.finger_act
        want_traj = record.trajectory
        traj_every = max(1, record.trajectory_every // ce)
        for k in range(n_ctrl):
            mocap_pos[mi] = P[k]
            mocap_quat[mi] = Q[k]
            ctrl[a0] = ctrl[a1] = half_w[k]
            mujoco.mj_step(m, d, ce)
            if contacts and d.ncon:
                b1 = geom_body[d.contact.geom1[: d.ncon]]
                b2 = geom_body[d.contact.geom2[: d.ncon]]
                for key, sa, sb in contacts:
                    if not touched[key]:
                        touched[key] = any((x in sa and y in sb) or (x in sb and y in sa) for x, y in zip(b1, b2))
            if k % check_every == 0 or k in snap_at:
                failure = self._diverged()
                if failure:
                    break
                last_good = self.get_state()
            if want_traj and k % traj_every == 0:
                traj_rows.append(self.get_state())
            if frame_every and k % frame_every == 0:
                frames.append(self.screenshot(record))
            if k in snap_at:
                shot = self.screenshot(record) if record.screenshots else None
                snapshots.append(self.snapshot(snap_at[k], shot))
        if failure:
            self.set_state(last_good)
        return Rollout(
            ok=failure is None,
            waypoints=tuple(waypoints),
            snapshots=tuple(snapshots),
            initial=initial,
            failure=failure,
            final_state=last_good if failure else self.get_state(),
            contacts=touched,
            trajectory=np.array(traj_rows) if traj_rows else None,
            frames=tuple(frames),
            sim_time_s=float(d.time),
            wall_time_s=time.perf_counter() - t_wall,
            solver=self.name,
        )

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> MujocoSimulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self):  # picklable for process pools: rebuild from the scene
        return {"scene": self.scene, "config": self.config}

    def __setstate__(self, st):
        self.__init__(st["scene"], st["config"])
