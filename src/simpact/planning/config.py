"""The planner's typed configuration, validated once: what every rollout records, the uninformed Gaussian
sampler, CEM, and ``PlannerConfig`` itself."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from pydantic import Field, model_validator

from simpact.actions.action2pose import MotionLimits
from simpact.core.types import Frozen
from simpact.planning.rollouts import StartMethod, default_workers
from simpact.sim.protocol import RecordOptions


class RecordSettings(Frozen):
    """What every planning rollout records (see ``simpact.sim.protocol.RecordOptions``)."""

    screenshots: bool = True
    camera: str | None = None
    width: int = Field(512, ge=16, description="screenshot size; at the VLM's image_max_side no resize is needed")
    height: int = Field(384, ge=16)
    animation: Literal["gif"] | None = Field(
        None,
        description="also write rollout.gif per rollout dir (costs about "
        "0.2 s each); the report animates the snapshots without it",
    )
    frames_every_s: float | None = Field(None, gt=0)

    contacts: bool = Field(True, description="report contact between every pair of objects and gripper-object")

    def options(self, object_names: Sequence[str] = ()) -> RecordOptions:
        names = list(object_names)
        pairs = [("gripper", n) for n in names] + [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
        return RecordOptions(
            screenshots=self.screenshots,
            camera=self.camera,
            width=self.width,
            height=self.height,
            frames_every_s=self.frames_every_s,
            contact_pairs=tuple(pairs) if self.contacts else (),
        )


class GaussianConfig(Frozen):
    """Uninformed sampling of gripper pose deltas (the no_sampler ablation and CEM's initial distribution)."""

    multiplier: int = Field(5, ge=1, description="no_sampler draws multiplier x K samples (the paper: 5x)")
    n_steps: int = Field(3, ge=1, description="6-D moves per sample")
    translation_std_m: float = Field(0.08, gt=0)
    rotation_std_rad: float = Field(0.3, ge=0)


class CEMConfig(Frozen):
    """Prompting-with-the-Future's CEM: the VLM only picks the best of each group."""

    samples: int = Field(81, ge=2)
    shown: int = Field(36, ge=1)
    group_size: int = Field(6, ge=2)
    iterations: int = Field(3, ge=1)
    n_steps: int = Field(3, ge=1)
    translation_std_m: float = Field(0.08, gt=0)
    rotation_std_rad: float = Field(0.3, ge=0)
    covariance_reg: float = Field(1e-5, ge=0, description="added to the refitted covariance's diagonal")

    @model_validator(mode="after")
    def _groups(self) -> CEMConfig:
        if self.shown > self.samples or self.shown % self.group_size:
            raise ValueError(
                f"cem.shown={self.shown} must be <= samples and a multiple of group_size={self.group_size}"
            )
        return self


class PlannerConfig(Frozen):
    """Planner settings. ``k`` initial proposals from ceil(k / proposals_per_call) sampling calls, then up to
    ``k_max - k`` optimization iterations."""

    variant: str = "simpact"
    k: int = Field(10, ge=1)
    k_max: int = Field(13, ge=1)
    proposals_per_call: int = Field(2, ge=1)
    workers: int = Field(default_factory=default_workers, ge=0, description="rollout processes; <= 1 runs in-process")
    start_method: StartMethod = "forkserver"
    image_max_side: int = Field(512, ge=32, description="images are downscaled to this longest side before sending")
    max_images: int = Field(
        64,
        ge=1,
        description="screenshots per optimizer/select request; beyond it final screenshots only, latest rollouts first",
    )
    seed: int = 0
    record: RecordSettings = RecordSettings()
    judge_initial: bool = Field(
        False,
        description="also judge the K initial rollouts and stop at a success there "
        "(Algorithm 1 judges only optimized ones)",
    )
    perceive_with_vlm: bool = Field(True, description="ask the VLM the physics questions Q1-Q5 during perception")
    max_repairs: int = Field(2, ge=0)
    concurrency: int = Field(
        8,
        ge=1,
        description="VLM calls in flight at most: the independent ones (sampling "
        "calls, judges of initial rollouts, CEM groups, verifications, physics questions of "
        "different objects) run concurrently; 1 asks one at a time",
    )
    max_calls: int | None = Field(
        None,
        ge=0,
        description="stop the run cleanly before VLM call max_calls + 1 "
        "(resumed calls count: the run directory made them)",
    )
    max_cost_usd: float | None = Field(
        None,
        ge=0,
        description="stop the run cleanly before a call that would take the cost (simpact.vlm.prices) above this",
    )
    motion: MotionLimits = MotionLimits()
    gaussian: GaussianConfig = GaussianConfig()
    cem: CEMConfig = CEMConfig()

    @model_validator(mode="after")
    def _kmax(self) -> PlannerConfig:
        if self.k_max < self.k:
            raise ValueError(f"k_max={self.k_max} must be >= k={self.k} (k_max - k optimization iterations)")
        return self
