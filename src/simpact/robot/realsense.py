"""RealSense capture (``pip install 'simpact[realsense]'``): one aligned, averaged RGB-D frame from a live camera
or from a recording, as a :class:`~simpact.robot.camera.Frame`.

Colour and depth stream at one resolution; depth is aligned to the colour image (``rs.align``) unless the two
streams are already registered (same intrinsics, identity extrinsics: aligning them again only adds rounding
holes); the camera's own hole-filling filter (and optionally its edge-preserving spatial filter) runs on each
aligned depth frame, then ``frames`` frames are averaged per pixel over the frames where that pixel has depth, which
halves the noise of four. Intrinsics: RealSense's ``ppx, ppy`` put pixel u's centre at u (OpenCV); simpact
puts it at u + 0.5 (docs/observation_format.md), so ``cx = ppx + 0.5``, ``cy = ppy + 0.5``.

Recordings: librealsense 2.59 records ROS 2 bags (``.db3``); older ``.bag`` files play back the same way.
:func:`write_recording` records synthetic frames through the SDK's software device, which is how the tests
(and anyone without a camera) make one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from simpact._optional import require
from simpact.core.types import CameraIntrinsics, Frozen
from simpact.errors import ConfigError
from simpact.robot.camera import Frame

_HOLE_FILLING = {"left": 0, "farthest": 1, "nearest": 2}


class CaptureConfig(Frozen):
    """How to capture: resolution and rate, how many frames to average, which of the camera's filters to run."""

    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fps: int = Field(30, gt=0)
    frames: int = Field(5, ge=1, le=300)  # depth frames averaged
    warmup_frames: int = Field(30, ge=0)  # a live camera's auto exposure settles over the first second
    hole_filling: Literal["off", "left", "farthest", "nearest"] = "farthest"  # farthest never invents an obstacle
    spatial_filter: bool = False  # edge-preserving smoothing (it also blurs thin objects)
    min_valid_fraction: float = Field(0.5, gt=0.0, le=1.0)  # depth kept where valid in this share of the frames
    source: str | None = None  # a recording (.db3 or .bag) instead of the live camera
    serial: str | None = None  # which camera, when several are plugged in
    timeout_s: float = Field(5.0, gt=0.0)


def rs_to_intrinsics(i) -> CameraIntrinsics:
    """RealSense intrinsics (pixel centres at integers) to simpact's (pixel centres at u + 0.5)."""
    return CameraIntrinsics(
        fx=float(i.fx),
        fy=float(i.fy),
        cx=float(i.ppx) + 0.5,
        cy=float(i.ppy) + 0.5,
        width=int(i.width),
        height=int(i.height),
    )


class RealSenseCamera:
    """A started RealSense pipeline (live or from a recording) that gives averaged, aligned frames."""

    def __init__(self, config: CaptureConfig = CaptureConfig()):
        rs = require("pyrealsense2", "RealSense capture")
        self.rs, self.config = rs, config
        self.live = config.source is None
        self.pipeline: Any = None  # pyrealsense2 objects (the SDK ships no types)
        self.sensors: Any = None
        if self.live:
            depth, color = self._start_live()
        else:
            depth, color = self._start_playback()
        self.intrinsics = rs_to_intrinsics(color.get_intrinsics())
        self.distortion = [float(c) for c in color.get_intrinsics().coeffs]
        self.registered = _registered(depth, color)
        self.align = None if self.registered else rs.align(rs.stream.color)
        self.filters = []
        if config.spatial_filter:
            self.filters.append(rs.spatial_filter())
        if config.hole_filling != "off":
            self.filters.append(rs.hole_filling_filter(_HOLE_FILLING[config.hole_filling]))
        self._warm = not self.live or config.warmup_frames == 0

    def _start_live(self):
        rs, config = self.rs, self.config
        cfg = rs.config()
        if config.serial:
            cfg.enable_device(config.serial)
        cfg.enable_stream(rs.stream.depth, config.width, config.height, rs.format.z16, config.fps)
        cfg.enable_stream(rs.stream.color, config.width, config.height, rs.format.rgb8, config.fps)
        self.pipeline = rs.pipeline()
        try:
            profile = self.pipeline.start(cfg)
        except RuntimeError as exc:
            raise ConfigError(
                f"could not start a RealSense camera ({exc}): check the USB 3 cable and port, that no "
                f"other program holds the camera, and that {config.width}x{config.height} at "
                f"{config.fps} fps is a mode of this camera (rs-enumerate-devices lists them)"
            ) from exc
        self.depth_scale = _unit(profile.get_device().first_depth_sensor().get_depth_scale())
        return (
            profile.get_stream(rs.stream.depth).as_video_stream_profile(),
            profile.get_stream(rs.stream.color).as_video_stream_profile(),
        )

    def _start_playback(self):
        """A recording played frame by frame (not in real time) into a deep syncer, so no frame is dropped."""
        rs = self.rs
        path = Path(self.config.source).expanduser()
        if not path.exists():
            raise ConfigError(f"no recording at {path}")
        try:
            dev = rs.context().load_device(str(path))
        except RuntimeError as exc:
            raise ConfigError(
                f"could not read the recording {path} ({exc}): librealsense 2.59 reads ROS 2 .db3 "
                "recordings and ROS 1 .bag files"
            ) from exc
        dev.set_real_time(False)
        self.queue = rs.frame_queue(256, keep_frames=True)
        self._pending: dict = {rs.stream.depth: [], rs.stream.color: []}
        self._out = rs.frame_queue(4, keep_frames=True)
        self.sensors, depth, color, self.depth_scale = [], None, None, None
        for s in dev.query_sensors():
            profiles = [p for p in s.get_stream_profiles() if p.stream_type() in (rs.stream.depth, rs.stream.color)]
            if not profiles:
                continue
            for p in profiles:
                if p.stream_type() == rs.stream.depth:
                    depth = p.as_video_stream_profile()
                    self.depth_scale = _unit(s.as_depth_sensor().get_depth_scale())
                else:
                    color = p.as_video_stream_profile()
            s.open(profiles)
            self.sensors.append(s)
        if depth is None or color is None:
            raise ConfigError(f"the recording {path} needs a depth and a colour stream")
        self._tolerance_ms = 500.0 / max(1, color.fps())
        for s in self.sensors:
            s.start(self.queue)
        return depth, color

    def _frameset(self):
        ms = int(self.config.timeout_s * 1000)
        if self.pipeline is not None:
            ok, fs = self.pipeline.try_wait_for_frames(ms)
            return fs if ok else None
        return self._next_pair(ms)

    def _next_pair(self, ms: int):
        """The next depth and colour frames of one instant (timestamps within half a frame period) as a frameset.
        librealsense's syncer splits the first pair of a recording whose sensors started apart, so pair here."""
        rs = self.rs
        while True:
            ok, f = self.queue.try_wait_for_frame(ms)
            if not ok:
                return None
            kind = f.get_profile().stream_type()
            other = rs.stream.color if kind == rs.stream.depth else rs.stream.depth
            t = f.get_timestamp()
            match = next((g for g in self._pending[other] if abs(g.get_timestamp() - t) <= self._tolerance_ms), None)
            if match is None:
                self._pending[kind].append(f)
                continue
            self._pending[other] = [g for g in self._pending[other] if g.get_timestamp() > match.get_timestamp()]
            self._pending[kind] = [g for g in self._pending[kind] if g.get_timestamp() > t]
            frames = [f, match] if kind == rs.stream.depth else [match, f]
            block = rs.processing_block(lambda _f, src, fr=frames: src.frame_ready(src.allocate_composite_frame(fr)))
            block.start(self._out)
            block.invoke(frames[0])
            return self._out.wait_for_frame().as_frameset()

    def capture(self) -> Frame:
        """Average ``frames`` aligned depth frames (and take the last colour image) into one Frame."""
        rs, cfg = self.rs, self.config
        if not self._warm:
            for _ in range(cfg.warmup_frames):
                self._frameset()
            self._warm = True
        depths: list[np.ndarray] = []
        rgb: np.ndarray | None = None
        t0 = time.perf_counter()
        while len(depths) < cfg.frames:
            fs = self._frameset()
            if fs is None:
                break
            if self.align is not None:
                fs = self.align.process(fs)
            d, c = fs.get_depth_frame(), fs.get_color_frame()
            if not d or not c:
                continue
            for f in self.filters:  # after alignment, so hole filling also fills the holes alignment leaves
                d = f.process(d)
            depths.append(np.asanyarray(d.get_data()).copy())
            rgb = _rgb(rs, c)
        if not depths or rgb is None:
            src = cfg.source or "the camera"
            raise ConfigError(f"no frames from {src} within {cfg.timeout_s} s (a recording may be at its end)")
        raw = np.stack(depths).astype(np.float64)  # (N, H, W) depth units
        valid = raw > 0
        count = valid.sum(0)
        need_n = max(1, math.ceil(cfg.min_valid_fraction * len(depths)))
        mean = np.where(count >= need_n, raw.sum(0) / np.maximum(count, 1), 0.0)
        depth_m = (mean * self.depth_scale).astype(np.float32)
        meta = {
            "frames_averaged": len(depths),
            "depth_unit_m": self.depth_scale,
            "registered": self.registered,
            "hole_filling": cfg.hole_filling,
            "spatial_filter": cfg.spatial_filter,
            "distortion": self.distortion,
            "source": cfg.source or "live",
            "seconds": time.perf_counter() - t0,
        }
        return Frame(rgb=rgb, depth_m=depth_m, intrinsics=self.intrinsics, meta=meta)

    def close(self) -> None:
        if getattr(self, "pipeline", None) is not None:
            try:
                self.pipeline.stop()
            except RuntimeError:
                pass
            self.pipeline = None
        for s in getattr(self, "sensors", None) or ():
            try:
                s.stop()
                s.close()
            except RuntimeError:
                pass
        self.sensors = None

    def __enter__(self) -> RealSenseCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _unit(scale: float) -> float:
    return float(f"{scale:.7g}")  # the SDK keeps the depth unit as a float32: 0.001 comes back as 0.0010000000475


def _registered(depth_profile, color_profile) -> bool:
    a, b = depth_profile.get_intrinsics(), color_profile.get_intrinsics()
    same = (a.width, a.height) == (b.width, b.height) and all(
        abs(getattr(a, k) - getattr(b, k)) < 1e-6 for k in ("fx", "fy", "ppx", "ppy")
    )
    if not same:
        return False
    try:
        ex = depth_profile.get_extrinsics_to(color_profile)
    except RuntimeError:
        return False
    return np.allclose(np.array(ex.rotation).reshape(3, 3), np.eye(3), atol=1e-9) and np.allclose(ex.translation, 0)


def _rgb(rs, color) -> np.ndarray:
    a = np.asanyarray(color.get_data())
    fmt = color.get_profile().format()
    if fmt == rs.format.bgr8:
        a = a[..., ::-1]
    elif fmt == rs.format.rgba8:
        a = a[..., :3]
    elif fmt == rs.format.bgra8:
        a = a[..., 2::-1]
    elif fmt != rs.format.rgb8:
        raise ConfigError(f"colour format {fmt} is not supported: record colour as rgb8 or bgr8")
    return np.ascontiguousarray(a, dtype=np.uint8)


# --- recordings without a camera -------------------------------------------------------------------------------
def write_recording(
    path: str | Path,
    rgb: Sequence[np.ndarray],
    depth_raw: Sequence[np.ndarray],
    color_intrinsics: CameraIntrinsics,
    depth_intrinsics: CameraIntrinsics | None = None,
    depth_unit_m: float = 0.001,
    T_color_depth: np.ndarray | None = None,
    fps: int = 30,
) -> Path:
    """Record synthetic frames (RGB uint8 (H, W, 3), depth uint16 (H, W) in ``depth_unit_m``) through
    pyrealsense2's software device into a recording that :class:`RealSenseCamera` plays back. Intrinsics are in
    simpact's convention (converted to RealSense's here); ``T_color_depth`` maps depth-camera points to the colour
    camera (default: identity, registered streams). librealsense 2.59 writes ``.db3`` (ROS 2) files."""
    rs = require("pyrealsense2", "writing a RealSense recording")
    path = Path(path)
    if path.suffix != ".db3":
        raise ConfigError(f"librealsense records ROS 2 bags: name the file *.db3, not {path.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    di = depth_intrinsics or color_intrinsics
    dev = rs.software_device()
    dsens, csens = dev.add_sensor("Stereo Module"), dev.add_sensor("RGB Camera")
    dprof = dsens.add_video_stream(_stream(rs, rs.stream.depth, rs.format.z16, 2, di, fps, uid=0))
    cprof = csens.add_video_stream(_stream(rs, rs.stream.color, rs.format.rgb8, 3, color_intrinsics, fps, uid=1))
    dsens.add_read_only_option(rs.option.depth_units, float(depth_unit_m))
    T = np.eye(4) if T_color_depth is None else np.asarray(T_color_depth, float)
    ex = rs.extrinsics()
    ex.rotation = [float(v) for v in T[:3, :3].T.ravel()]  # librealsense stores the rotation column-major
    ex.translation = [float(v) for v in T[:3, 3]]
    dprof.register_extrinsics_to(cprof, ex)
    recorder = rs.recorder(str(path), dev)
    queue = rs.frame_queue(len(rgb) * 2 + 2)
    dsens.open(dprof)
    csens.open(cprof)
    dsens.start(queue)
    csens.start(queue)
    for k, (c, d) in enumerate(zip(rgb, depth_raw)):
        stamp = 1000.0 * k / fps
        dsens.on_video_frame(_frame(rs, np.ascontiguousarray(d, np.uint16), 2, dprof, stamp, k, depth_unit_m))
        csens.on_video_frame(_frame(rs, np.ascontiguousarray(c, np.uint8), 3, cprof, stamp, k))
    # Frames reach the recorder on librealsense's own threads: stopping the sensors before every frame has come
    # through (the queue sees each one after the recorder) can leave the last one out of the file under load.
    delivered, t0 = 0, time.monotonic()
    while delivered < 2 * len(rgb) and time.monotonic() - t0 < 10.0:
        ok, _f = queue.try_wait_for_frame(100)
        delivered += int(ok)
    for s in (dsens, csens):
        s.stop()
        s.close()
    recorder.pause()
    del recorder
    return path


def _stream(rs, kind, fmt, bpp, K: CameraIntrinsics, fps, uid):
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy = K.width, K.height, K.fx, K.fy
    i.ppx, i.ppy = K.cx - 0.5, K.cy - 0.5
    i.model, i.coeffs = rs.distortion.brown_conrady, [0.0] * 5
    s = rs.video_stream()
    s.type, s.index, s.uid, s.width, s.height, s.fps, s.bpp, s.fmt, s.intrinsics = (
        kind,
        0,
        uid,
        K.width,
        K.height,
        fps,
        bpp,
        fmt,
        i,
    )
    return s


def _frame(rs, pixels, bpp, profile, stamp, number, depth_unit=None):
    f = rs.software_video_frame()
    f.pixels, f.bpp, f.stride = pixels, bpp, pixels.shape[1] * bpp
    f.timestamp, f.domain, f.frame_number = stamp, rs.timestamp_domain.hardware_clock, number
    f.profile = profile.as_video_stream_profile()
    if depth_unit is not None:
        f.depth_units = float(depth_unit)
    return f


# --- an observation directory -------------------------------------------------------------------------------------
def write_capture(
    frame: Frame, out: str | Path, *, T_world_cam: np.ndarray | None, instruction: str | None, robot: dict | None
) -> dict:
    """Write ``frame`` as an observation directory (docs/observation_format.md) and say what it holds.

    With the calibrated ``T_world_cam``, the instruction and the robot's state (``robot.json``'s fields: gripper,
    workspace, base_pose) it is a complete observation, checked by loading it back. Without them it holds the
    images and the intrinsics (``camera.json`` with T_world_cam the identity, the camera's own frame) and whatever
    else was given (``robot.json`` for eye-to-hand): what ``simpact calibrate`` reads.
    """
    import json

    from PIL import Image

    from simpact.core.observation import Observation
    from simpact.core.types import CameraSpec

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    missing = [
        n for n, v in (("calibration", T_world_cam), ("instruction", instruction), ("robot state", robot)) if v is None
    ]
    T = np.eye(4) if T_world_cam is None else np.asarray(T_world_cam, float)
    if instruction is not None and robot is not None and T_world_cam is not None:
        from simpact.core.types import GripperState, Pose, WorkspaceLimits

        obs = frame.observation(
            T,
            instruction,
            GripperState.model_validate(robot["gripper"]),
            WorkspaceLimits.model_validate(robot.get("workspace", {})),
            Pose.model_validate(robot["base_pose"]) if robot.get("base_pose") else None,
        )
        obs.save(d)
        Observation.load(d)
    else:
        Image.fromarray(frame.rgb).save(d / "rgb.png")
        np.save(d / "depth.npy", np.nan_to_num(frame.depth_m, nan=0.0).astype(np.float32))
        (d / "camera.json").write_text(
            CameraSpec.from_matrix(frame.intrinsics, T, "realsense").model_dump_json(indent=1)
        )
        if robot is not None:  # eye-to-hand calibration reads each capture's TCP pose
            (d / "robot.json").write_text(json.dumps(robot, indent=1))
        if instruction is not None:
            (d / "instruction.txt").write_text(instruction.strip() + "\n")
    (d / "capture.json").write_text(json.dumps(frame.meta or {}, indent=1))
    valid = float(np.mean(frame.depth_m > 0))
    return {
        "ok": True,
        "out": str(d),
        "complete": not missing,
        "missing": missing,
        "frame": "world" if T_world_cam is not None else "camera",
        "intrinsics": frame.intrinsics.model_dump(),
        "valid_depth_fraction": round(valid, 4),
        "gripper": (robot or {}).get("gripper"),
        **{k: v for k, v in (frame.meta or {}).items() if k != "seconds"},
    }
