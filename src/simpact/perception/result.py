"""What perception hands back: its configuration, one diagnostics record per object, and the perceived scene
with everything that led to it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field

from simpact.core.frames import TableFrame
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import Frozen
from simpact.perception.completion import CompletionConfig
from simpact.perception.objects import ObjectQuery
from simpact.perception.physics import Clamp
from simpact.perception.reconstruct import RigidFit
from simpact.perception.segment import SegmenterConfig

MIN_SEGMENT_PX = 20  # fewer pixels are no object: neither a segment for a query nor a neighbour of a rope's end


class PerceptionConfig(Frozen):
    segmenter: SegmenterConfig = SegmenterConfig()
    mpm_spacing_m: float = Field(0.006, gt=0)  # from the MPM grid: dx / particles per axis
    rope_spacing_m: float = Field(0.012, gt=0)  # from the rope solver's segment length
    icp: bool = True
    max_table_offset_m: float = Field(0.005, ge=0)  # a larger |plane z| is reported
    max_table_tilt_deg: float = Field(2.0, ge=0)
    # Median of the depth over this many pixels square, within each object's mask, before fitting: the hull
    # extremes of raw D435-like noise (sigma 2-3 mm) make boxes about 1 cm too long along the view. Only for depth
    # at least this noisy on the table (``Plane.residual_m``): on clean depth (a benchmark's render) the window
    # mixes a small object's top with its sides (a 4 cm puck comes out 5 cm wide).
    depth_median_px: int = Field(5, ge=0)
    depth_median_min_noise_m: float = Field(0.0005, ge=0)
    # The locate question (``perception.grounding``): asked for the objects colour and shape cannot decide
    # ("auto"), for every rigid object ("always"), or never (colour and shape alone).
    grounding: Literal["auto", "always", "never"] = "auto"
    completion: CompletionConfig = CompletionConfig()  # when a completed mesh replaces the primitive fit


@dataclass(frozen=True)
class ObjectDiagnostics:
    name: str
    query: str  # the VLM's name ("pink bowl")
    kind: str
    role: str
    shape: str
    n_points: int
    mask_pixels: int
    score: float
    size_m: tuple[float, float, float] | None = None
    position_m: tuple[float, float, float] | None = None
    yaw_deg: float | None = None
    n_particles: int | None = None
    icp_rmse_m: float | None = None
    sources: tuple[tuple[str, str], ...] = ()
    note: str = ""
    # What it rests on: "table", another scene object's name (a bin it lies in), "surface" (one not in the
    # scene) or "gripper" (it hangs from the jaws), and that surface's height above the table (the object's bottom
    # in the scene; for a held object its own lowest point).
    support: str = "table"
    support_height_m: float = 0.0


@dataclass(frozen=True, eq=False)
class PerceivedScene:
    scene: SceneSpec
    objects: tuple[ObjectDiagnostics, ...]
    clamps: tuple[Clamp, ...]
    timings_s: dict[str, float]
    table_normal: tuple[float, float, float]
    table_offset_m: float
    warnings: tuple[str, ...] = ()
    queries: tuple[ObjectQuery, ...] = ()
    masks: dict[str, np.ndarray] = field(default_factory=dict)  # scene name -> (H, W) bool
    meshes: dict[str, object] = field(default_factory=dict)  # scene name -> trimesh (object frame)
    parts: dict[str, tuple] = field(default_factory=dict)
    fits: dict[str, RigidFit] = field(default_factory=dict)
    rope_free_end: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    rgb: np.ndarray | None = None
    frame: TableFrame = field(default_factory=TableFrame.identity)  # the scene's frame in the observation's world
    observation: Observation | None = None  # the observation as perceived, in the scene's (table) frame
    # rope name -> metres of table hidden from the camera beyond its free end (``occlusion.hidden_run``): the end
    # seen is then not the rope's end, and no length for the hidden part is guessed
    rope_hidden_end_m: dict[str, float] = field(default_factory=dict)
    grounded: dict[str, str] = field(default_factory=dict)  # query name -> who located it ("vlm", "offline", ...)

    def summary(self) -> dict:
        return {
            "objects": [asdict(o) for o in self.objects],
            "clamps": [asdict(c) for c in self.clamps],
            "timings_s": {k: round(v, 4) for k, v in self.timings_s.items()},
            "table_normal": [round(v, 5) for v in self.table_normal],
            "table_offset_m": round(self.table_offset_m, 5),
            "rope_free_end_m": {k: [round(x, 4) for x in v] for k, v in self.rope_free_end.items()},
            "rope_hidden_end_m": dict(self.rope_hidden_end_m),
            "warnings": list(self.warnings),
            "grounded": dict(self.grounded),
            "frame": self.frame.to_json(),
        }
