"""A Franka arm (Panda or FR3 with the Franka Hand) as a simpact :class:`~simpact.worlds.protocol.World`, through
franky (``pip install 'simpact[franka]'``).

Frames: the world frame is the robot's base frame (franky's ``O``): x forward, z up. ``observe()`` reads the TCP
(franky's end-effector pose ``O_T_EE`` times ``tcp_in_ee``) and the hand's width, and captures one RGB-D frame
from the camera with the calibrated ``T_world_cam``. ``execute()`` passes the whole plan through the safety layer
(``simpact.robot.safety``) before it sends anything, then sends one Cartesian motion per waypoint (at least the
waypoint's duration long; the arm's trajectory generator capped at the safety layer's speeds and accelerations)
while the hand moves to the waypoint's width (capped at its 8 cm stroke: simpact's 0.1 m "fully open" opens it
fully). Any exception, a reflex, or a TCP further than ``max_tracking_error_m`` from a reached waypoint stops
the arm and the hand, and is the execution's fault; nothing further is sent.

Dry run: with ``dry_run=None`` (the default) the first ``execute()`` for a robot host only prints the motions
and a top-down picture of the path, and returns a fault saying so; it leaves a marker in ``state_dir`` and later
executions move. ``dry_run=True`` always prints, ``dry_run=False`` always moves.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np
from pydantic import Field, ValidationError

from simpact._optional import require
from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import Frozen, GripperState, Pose, Waypoint
from simpact.errors import ConfigError
from simpact.robot.camera import CameraSource
from simpact.robot.safety import SafePlan, SafetyLimits, SafetyViolation, Segment, check_plan, describe_plan
from simpact.worlds.protocol import Execution

CONFIG_ENV = "SIMPACT_FRANKA_CONFIG"
DEFAULT_CONFIG = Path("~/.config/simpact/franka.json")


class FrankaConfig(Frozen):
    """Everything the Franka world needs; read from ``$SIMPACT_FRANKA_CONFIG`` (default
    ``~/.config/simpact/franka.json``), then overridden by the factory's options."""

    host: str = "172.16.0.2"  # the arm's FCI address (Franka's default for a direct connection)
    safety: SafetyLimits = SafetyLimits()
    dry_run: bool | None = None  # None: dry run the first time for this host, then move
    state_dir: str = "~/.cache/simpact/franka"
    calibration: str | None = None  # the T_world_cam file `simpact calibrate` wrote
    camera: Literal["realsense", "none"] = "realsense"
    camera_options: dict[str, Any] = Field(default_factory=dict)  # simpact.robot.realsense.CaptureConfig fields
    tcp_in_ee: Pose = Pose()  # the TCP in franky's end-effector frame (identity: the Franka Hand's EE frame)
    grasp_force_n: float = Field(20.0, gt=0.0, le=70.0)
    max_tracking_error_m: float = Field(0.02, gt=0.0)
    realtime: Literal["enforce", "ignore"] = "enforce"  # "ignore" without a real-time kernel (simulators)
    gripper_speed_m_s: tuple[float, float] = (0.01, 0.1)  # the hand's slowest and fastest speed


def load_config(path: str | Path | None = None, **overrides: Any) -> FrankaConfig:
    """The config file (if any) with ``overrides`` on top; a typo is an error naming the valid fields."""
    p = Path(path or os.environ.get(CONFIG_ENV, DEFAULT_CONFIG)).expanduser()
    data: dict[str, Any] = {}
    if p.exists():
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p} is not valid JSON: {exc}") from exc
    elif path is not None:
        raise ConfigError(f"no Franka config at {p}")
    data.update(overrides)
    try:
        return FrankaConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(
            f"invalid Franka config ({p}): {exc}; valid fields: {', '.join(FrankaConfig.model_fields)}"
        ) from exc


class FrankyArm:
    """The boundary to the arm: franky's Robot and Gripper. Everything that moves the robot goes through
    :meth:`move`, and it takes only a checked :class:`~simpact.robot.safety.Segment`."""

    def __init__(
        self,
        host: str,
        limits: SafetyLimits,
        *,
        tcp_in_ee: Pose = Pose(),
        realtime: str = "enforce",
        grasp_force_n: float = 20.0,
        gripper_speed_m_s: tuple[float, float] = (0.01, 0.1),
    ):
        franky = require("franky", "the Franka world")
        self._f = franky
        rt = franky.RealtimeConfig.Enforce if realtime == "enforce" else franky.RealtimeConfig.Ignore
        try:
            self.robot = franky.Robot(host, realtime_config=rt)
            self.gripper = franky.Gripper(host)
        except Exception as exc:
            raise ConfigError(
                f"could not connect to the Franka at {host} ({type(exc).__name__}: {exc}): check the "
                "network cable to the control box, that FCI is activated in Desk and the brakes are "
                "open, and the host in the config"
            ) from exc
        self.robot.recover_from_errors()
        # The arm's own trajectory generator never exceeds the safety layer's speeds and accelerations.
        self.robot.translation_velocity_limit.set(min(limits.max_speed_m_s, self.robot.translation_velocity_limit.max))
        self.robot.translation_acceleration_limit.set(
            min(limits.max_accel_m_s2, self.robot.translation_acceleration_limit.max)
        )
        self.robot.rotation_velocity_limit.set(
            min(limits.max_angular_speed_rad_s, self.robot.rotation_velocity_limit.max)
        )
        self.robot.rotation_acceleration_limit.set(
            min(limits.max_angular_accel_rad_s2, self.robot.rotation_acceleration_limit.max)
        )
        self.T_ee_tcp = tcp_in_ee.as_matrix()
        self.grasp_force_n, self.speed_range = grasp_force_n, gripper_speed_m_s

    def tcp_pose(self) -> Pose:
        a = self.robot.current_cartesian_state.pose.end_effector_pose
        x, y, z, w = (float(v) for v in a.quaternion)
        T = geo.make_transform(geo.quat_to_matrix(np.array([w, x, y, z])), np.asarray(a.translation, float))
        return Pose.from_matrix(T @ self.T_ee_tcp)

    def width(self) -> float:
        return float(self.gripper.width)

    def move(self, seg: Segment) -> None:
        """One checked segment: a Cartesian motion of at least its duration while the hand moves to its width."""
        if not isinstance(seg, Segment):
            raise TypeError("FrankyArm.move takes only a Segment from simpact.robot.safety.check_plan")
        f = self._f
        T_ee = seg.target.as_matrix() @ geo.invert_transform(self.T_ee_tcp)
        w, x, y, z = geo.matrix_to_quat(T_ee[:3, :3])
        target = f.Affine(T_ee[:3, 3], np.array([x, y, z, w]))
        ms = max(1, int(round(seg.duration_s * 1000)))
        motion = f.CartesianWaypointMotion([f.CartesianWaypoint(target, minimum_time=f.Duration(ms))])
        fut = None
        dw = seg.width_m - self.width()
        if abs(dw) > 0.002:
            speed = float(np.clip(abs(dw) / seg.duration_s, *self.speed_range))
            fut = (
                self.gripper.move_async(seg.width_m, speed)
                if dw > 0
                else self.gripper.grasp_async(
                    seg.width_m, speed, self.grasp_force_n, epsilon_inner=0.005, epsilon_outer=0.1
                )
            )
        self.robot.move(motion)
        if fut is not None and not fut.get():
            raise RuntimeError(f"the hand did not reach {seg.width_m:.3f} m (width now {self.width():.3f} m)")

    def has_errors(self) -> bool:
        return bool(self.robot.has_errors)

    def stop(self) -> None:
        for stop in (self.robot.stop, self.gripper.stop):
            try:
                stop()
            except Exception:  # stopping is best effort: the fault is already being reported
                pass

    def close(self) -> None:
        self.stop()


class FrankaWorld:
    """A Franka arm and a calibrated camera as a World (module docstring). ``arm`` and ``camera`` are injectable:
    tests pass a recorder arm and canned frames; the factory builds franky and RealSense ones."""

    def __init__(
        self,
        instruction: str,
        config: FrankaConfig,
        *,
        arm: Any = None,
        camera: CameraSource | None = None,
        T_world_cam: np.ndarray | None = None,
        out: TextIO | None = None,
    ):
        if not instruction.strip():
            raise ConfigError("the Franka world needs an instruction: --world 'franka:Push the red box forward'")
        self.instruction, self.config = instruction.strip(), config
        self.limits = config.safety
        self.arm = (
            arm
            if arm is not None
            else FrankyArm(
                config.host,
                config.safety,
                tcp_in_ee=config.tcp_in_ee,
                realtime=config.realtime,
                grasp_force_n=config.grasp_force_n,
                gripper_speed_m_s=config.gripper_speed_m_s,
            )
        )
        self.camera = camera
        self.T_world_cam = T_world_cam
        self.out = out
        self.history: list[dict] = []  # per execute(): the fault, each waypoint's TCP error and the hand's width

    # --- the World protocol ----------------------------------------------------------------------------------
    def observe(self) -> Observation:
        if self.camera is None or self.T_world_cam is None:
            raise ConfigError(
                "the Franka world has no calibrated camera: set 'calibration' (the file `simpact "
                "calibrate` writes) and 'camera' in the Franka config (docs/real_robot.md)"
            )
        frame = self.camera.capture()
        return frame.observation(
            self.T_world_cam,
            self.instruction,
            self.gripper_state(),
            self.limits.effective_workspace(),
            robot_base=Pose(),
        )

    def gripper_state(self) -> GripperState:
        return GripperState(pose=self.arm.tcp_pose(), width_m=min(max(self.arm.width(), 0.0), 0.1))

    def execute(self, waypoints: Sequence[Waypoint]) -> Execution:
        t0 = time.perf_counter()
        try:
            plan = check_plan(self.arm.tcp_pose(), waypoints, self.limits)
        except SafetyViolation as exc:
            return self._done(t0, f"safety layer refused the plan, nothing moved: {exc}", [])
        except Exception as exc:
            return self._done(t0, f"robot state unreadable, nothing moved: {type(exc).__name__}: {exc}", [])
        if self._dry():
            self._print(describe_plan(plan, self.config.host))
            self._arm_marker().parent.mkdir(parents=True, exist_ok=True)
            self._arm_marker().write_text(json.dumps({"host": self.config.host, "time": time.time()}))
            return self._done(
                t0,
                "dry run: the motions were printed, nothing was sent to the robot; run again to "
                "move (or set dry_run=false)",
                [],
                observe=False,
            )
        return self._run(plan, t0)

    def verdict(self):  # a real scene has no ground truth
        return None

    def close(self) -> None:
        for part in (self.arm, self.camera):
            close = getattr(part, "close", None)
            if callable(close):
                close()

    def __enter__(self) -> FrankaWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals --------------------------------------------------------------------------------------------
    def _run(self, plan: SafePlan, t0: float) -> Execution:
        errors: list[float] = []
        self._widths: list[float] = []
        for seg in plan.segments:
            try:
                self.arm.move(seg)
                reached = self.arm.tcp_pose()
                if self.arm.has_errors():
                    raise RuntimeError("the robot reports an error (a reflex) after the motion")
            except BaseException as exc:
                self.arm.stop()
                if not isinstance(exc, Exception):
                    self.history.append({"failure": f"interrupted at waypoint {seg.index}", "tracking_m": errors})
                    raise
                return self._done(
                    t0,
                    f"waypoint {seg.index + 1}/{len(plan.segments)}: the arm stopped on {type(exc).__name__}: {exc}",
                    errors,
                )
            err = float(np.linalg.norm(reached.p - seg.target.p))
            errors.append(err)
            self._widths.append(float(self.arm.width()))
            if err > self.config.max_tracking_error_m:
                self.arm.stop()
                return self._done(
                    t0,
                    f"waypoint {seg.index + 1}/{len(plan.segments)}: the TCP stopped {err * 1000:.0f} mm "
                    f"from the target (max_tracking_error_m={self.config.max_tracking_error_m})",
                    errors,
                )
        return self._done(t0, None, errors)

    def _done(self, t0: float, failure: str | None, errors: list[float], observe: bool = True) -> Execution:
        self.history.append({"failure": failure, "tracking_m": errors, "widths_m": list(getattr(self, "_widths", []))})
        self._widths = []
        obs = None
        if observe and self.camera is not None and self.T_world_cam is not None:
            try:
                obs = self.observe()
            except Exception as exc:  # the motion's outcome stands; the missing picture is said
                failure = failure or f"the camera failed after the motion: {type(exc).__name__}: {exc}"
        return Execution(obs, time.perf_counter() - t0, failure=failure)

    def _dry(self) -> bool:
        if self.config.dry_run is not None:
            return self.config.dry_run
        return not self._arm_marker().exists()

    def _arm_marker(self) -> Path:
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", self.config.host)
        return Path(self.config.state_dir).expanduser() / f"dry-run-done-{safe}.json"

    def _print(self, text: str) -> None:
        print(text, file=self.out or sys.stdout, flush=True)


def make_franka(
    task: str,
    seed: int = 0,
    *,
    config: str | None = None,
    arm: Any = None,
    camera: CameraSource | None = None,
    camera_factory: Callable[[FrankaConfig], CameraSource] | None = None,
    out: TextIO | None = None,
    **options: Any,
) -> FrankaWorld:
    """``--world franka:INSTRUCTION``: the Franka world for an instruction (the task part is the instruction's
    text). ``config`` names a config file; other options override its fields (``host``, ``dry_run``, ...)."""
    del seed  # a real scene has no seed
    cfg = load_config(config, **options)
    T = None
    if cfg.calibration is not None:
        from simpact.robot.calibration import load_calibration

        T = load_calibration(cfg.calibration).T_world_cam
    if camera is None and cfg.camera == "realsense" and T is not None:
        if camera_factory is not None:
            camera = camera_factory(cfg)
        else:
            from simpact.robot.realsense import CaptureConfig, RealSenseCamera

            camera = RealSenseCamera(CaptureConfig.model_validate(cfg.camera_options))
    return FrankaWorld(
        task.replace("_", " ") if " " not in task else task, cfg, arm=arm, camera=camera, T_world_cam=T, out=out
    )


make_franka.tasks = lambda: []  # type: ignore[attr-defined]  # any instruction: franka:"Push the box forward"
