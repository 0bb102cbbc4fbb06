"""What a bench runs, validated once: methods (a planner variant with overrides, ``simpact:k=3``), trials (one
world task, one method, one seed) and the bench itself (``BenchConfig``).

A method spec is ``VARIANT[:KEY=VALUE,...]`` with keys ``k`` (initial proposals; ``k_max`` follows as k + 3
unless given, as in ``simpact plan --k``), ``k_max`` and ``seed`` (the planner's own seed, default 0 as in
``simpact demo``: the trial seed picks the world, so a trial is exactly ``simpact demo --seed N``).
"""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from simpact.core.types import Frozen
from simpact.errors import ConfigError

_METHOD_KEYS = ("k", "k_max", "seed")
_HOW_NOT_WHAT = ("workers", "start_method", "concurrency")


class MethodSpec(Frozen):
    """A planner variant and the planner settings it overrides; ``label`` is how tables and trials name it."""

    variant: str
    k: int | None = Field(None, ge=1)
    k_max: int | None = Field(None, ge=1)
    seed: int | None = None

    @property
    def label(self) -> str:
        opts = [f"{key}={getattr(self, key)}" for key in _METHOD_KEYS if getattr(self, key) is not None]
        return self.variant + (":" + ",".join(opts) if opts else "")

    @property
    def slug(self) -> str:
        """The label as a directory name (``simpact:k=3`` -> ``simpact_k3``)."""
        return re.sub(r"[^A-Za-z0-9_.-]+", "", self.label.replace(":", "_").replace(",", "_"))

    def planner_fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {"variant": self.variant}
        if self.k is not None:
            out["k"] = self.k
            out["k_max"] = self.k_max if self.k_max is not None else self.k + 3
        elif self.k_max is not None:
            out["k_max"] = self.k_max
        if self.seed is not None:
            out["seed"] = self.seed
        return out


def parse_method(text: str) -> MethodSpec:
    """``"simpact:k=3,k_max=6"`` -> ``MethodSpec(variant="simpact", k=3, k_max=6)``; unknown variants and keys
    are refused with the valid ones."""
    from simpact.planning.variants import get as get_variant

    variant, _, rest = str(text).strip().partition(":")
    get_variant(variant)  # unknown names fail here, listing the valid ones
    fields: dict[str, Any] = {"variant": variant}
    for pair in filter(None, (p.strip() for p in rest.split(","))):
        key, sep, value = pair.partition("=")
        if not sep or key.strip() not in _METHOD_KEYS:
            raise ConfigError(f"method {text!r}: {pair!r} is not KEY=VALUE with KEY one of {', '.join(_METHOD_KEYS)}")
        try:
            fields[key.strip()] = int(value)
        except ValueError as exc:
            raise ConfigError(f"method {text!r}: {key}={value!r} is not an integer") from exc
    try:
        return MethodSpec(**fields)
    except ValueError as exc:
        raise ConfigError(f"method {text!r}: {exc}") from exc


def parse_methods(text: str) -> tuple[MethodSpec, ...]:
    """``"simpact,simpact:k=3,k_max=6,cem"`` -> three methods: a comma before ``KEY=VALUE`` continues the
    method before it, any other comma starts a new one."""
    parts: list[str] = []
    for tok in filter(None, (t.strip() for t in str(text).split(","))):
        if "=" in tok and ":" not in tok and parts:
            parts[-1] += "," + tok
        else:
            parts.append(tok)
    if not parts:
        raise ConfigError(f"--methods names no method: {text!r}")
    return tuple(parse_method(p) for p in parts)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"1000-1009"``, ``"1000,1003,1010-1012"`` -> the seeds, in order, without repeats."""
    out: list[int] = []
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        lo, sep, hi = part.partition("-")
        try:
            seeds = range(int(lo), int(hi) + 1) if sep else [int(lo)]
        except ValueError as exc:
            raise ConfigError(f"--seeds takes N, A-B or a comma list of them, got {part!r}") from exc
        out += [s for s in seeds if s not in out]
    if not out:
        raise ConfigError(f"--seeds names no seed: {text!r}")
    return tuple(out)


class TrialSpec(Frozen):
    """One trial: a world's task, a method and a seed, with everything needed to run it anywhere."""

    world: str
    task: str
    method: MethodSpec
    seed: int
    world_options: dict[str, Any] = Field(default_factory=dict)
    move: str | None = None  # the world seen in a moved frame ("x,y,z[,yaw_deg]", simpact.worlds.moved)
    vlm: str
    vlm_options: dict[str, Any] = Field(default_factory=dict)
    max_attempts: int = Field(3, ge=1)
    record: bool = False  # every VLM exchange to the run directory's transcript.jsonl (replayable)
    planner: dict[str, Any]  # PlannerConfig fields (validated when the bench is built)
    provenance: dict[str, Any] = Field(default_factory=dict)  # package version and git revision of the bench

    @property
    def trial_id(self) -> str:
        return f"{self.world}:{self.task}/{self.method.label}/{self.seed}"

    @property
    def run_dir(self) -> str:
        """The trial's run directory, relative to the bench directory."""
        return f"runs/{self.world}/{self.task}/{self.method.slug}/seed_{self.seed}"

    def config_hash(self) -> str:
        """sha256 of what decides the trial's outcome (not the provenance): a run directory holding another
        configuration is refused instead of resumed."""
        body = self.model_dump(mode="json", exclude={"provenance", "record"})  # recording changes no outcome
        for how in _HOW_NOT_WHAT:  # how many processes roll out (calls in flight) does not change an outcome
            body["planner"].pop(how, None)
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


class BenchConfig(Frozen):
    """A whole bench: tasks x methods x seeds on one world with one VLM backend."""

    world: str = "lab"
    world_options: dict[str, Any] = Field(default_factory=dict)
    move: str | None = None
    tasks: tuple[str, ...]
    methods: tuple[MethodSpec, ...]
    seeds: tuple[int, ...]
    vlm: str = "offline"
    vlm_options: dict[str, Any] = Field(default_factory=dict)
    max_attempts: int = Field(3, ge=1)
    record: bool = Field(False, description="each trial's VLM exchanges to its run directory's transcript.jsonl")
    planner: dict[str, Any] = Field(
        default_factory=dict,
        description="PlannerConfig fields every method shares "
        "(concurrency, max_calls, max_cost_usd, ...); a method's own override wins",
    )
    workers: int = Field(1, ge=1, description="trials at once")
    rollout_workers: int | None = Field(
        None,
        ge=0,
        description="rollout processes per trial; default: the cores "
        "left per trial (1 runs rollouts in the trial's process)",
    )
    executor: Literal["local", "ray"] = "local"
    ray_storage: Literal["copy", "shared"] = Field(
        "copy",
        description="copy: a Ray worker runs the trial in a "
        "local folder and sends the run directory back; shared: it writes "
        "straight into the bench directory (the same path on every node)",
    )
    retry_errors: bool = False

    @field_validator("tasks", "methods", "seeds")
    @classmethod
    def _nonempty(cls, v):
        if not v:
            raise ValueError("must name at least one")
        return v

    @model_validator(mode="after")
    def _unique(self) -> BenchConfig:
        labels = [m.label for m in self.methods]
        if len(set(labels)) != len(labels) or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"tasks and methods must be unique: {list(self.tasks)}, {labels}")
        return self

    def trial_specs(self, provenance: dict[str, Any] | None = None) -> list[TrialSpec]:
        """Every trial, task-major then method then seed (the order tables list them in)."""
        from simpact.planning.config import PlannerConfig

        rw = self.rollout_workers if self.rollout_workers is not None else default_rollout_workers(self.workers)
        out = []
        for task in self.tasks:
            for m in self.methods:
                try:
                    planner = PlannerConfig(**{"workers": rw, **self.planner, **m.planner_fields()}).model_dump(
                        mode="json"
                    )
                except ValueError as exc:
                    raise ConfigError(f"method {m.label!r}: {exc}") from exc
                for seed in self.seeds:
                    out.append(
                        TrialSpec(
                            world=self.world,
                            task=task,
                            method=m,
                            seed=seed,
                            world_options=dict(self.world_options),
                            move=self.move,
                            vlm=self.vlm,
                            vlm_options=dict(self.vlm_options),
                            max_attempts=self.max_attempts,
                            record=self.record,
                            planner=planner,
                            provenance=dict(provenance or {}),
                        )
                    )
        return out


def default_rollout_workers(trial_workers: int) -> int:
    """Cores left per trial: with 2 cores and 2 trials at once, rollouts run in each trial's own process."""
    import os

    return max(1, (os.cpu_count() or 1) // max(1, trial_workers))
