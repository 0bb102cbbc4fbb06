"""Identification from the executed attempt: fit the physical parameters that matter to what the world did.

The re-perceived outcome of an attempt is compared with the chosen plan's own rollout (the same executed
waypoints in the attempt's scene), objects matched by their scene names; where they disagree beyond
``IdentifyConfig``'s tolerances, rollouts of those waypoints with one parameter of one involved object scaled
(friction and mass of rigid objects, friction and Young's modulus of ropes, Young's modulus and yield stress of
MPM bodies, clamped into perception's ranges), then a geometric line search along the best direction, find the
smallest change that explains the outcome, because a perceived parameter can be off by an order of magnitude.
The errors, the score and the rules of the choice are in docs/planning.md ("Identification").
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, model_validator

from simpact.core import geometry as geo
from simpact.core.scene import DeformableObject, RigidObject, SceneSpec
from simpact.core.types import Frozen, Waypoint
from simpact.sim.measures.distances import chamfer_distance_m
from simpact.sim.protocol import RecordOptions, Rollout, Snapshot

if TYPE_CHECKING:
    from simpact.planning.rollouts import StartMethod


class IdentifyConfig(Frozen):
    """Thresholds and budget of identification (see the module docstring)."""

    position_tol_m: float = Field(0.015, gt=0, description="rigid final position disagreement (metres)")
    yaw_tol_deg: float = Field(10.0, gt=0, description="rigid final yaw disagreement (degrees)")
    shape_tol_m: float = Field(0.015, gt=0, description="deformable Chamfer distance disagreement (metres)")
    moved_m: float = Field(
        0.005, ge=0, description="an object that moved this much (predicted or observed) is involved"
    )
    max_rollouts: int = Field(8, ge=1, le=32, description="candidate rollouts per identification")
    factors: tuple[float, ...] = Field(
        (0.5, 2.0, 0.25, 4.0), min_length=1, description="scale factors tried on each parameter, in this order"
    )
    min_improvement: float = Field(
        0.25, gt=0, lt=1, description="the best candidate must cut the score by this fraction"
    )
    continue_rollouts: int = Field(3, ge=0, le=16, description="second-round rollouts along the best direction")

    @model_validator(mode="after")
    def _check(self) -> IdentifyConfig:
        if any(not (math.isfinite(f) and f > 0 and f != 1) for f in self.factors):
            raise ValueError("factors must be finite, positive and not 1")
        return self


@dataclass(frozen=True)
class ObjectError:
    """One object's disagreement between a simulated final state and the observed one."""

    name: str
    kind: str  # "rigid" | "deformable"
    position_m: float | None = None
    yaw_deg: float | None = None
    shape_m: float | None = None

    def score(self, cfg: IdentifyConfig) -> float:
        s = 0.0
        s += (self.position_m or 0.0) / cfg.position_tol_m
        s += (self.yaw_deg or 0.0) / cfg.yaw_tol_deg
        s += (self.shape_m or 0.0) / cfg.shape_tol_m
        return s

    def over(self, cfg: IdentifyConfig) -> bool:
        return (
            (self.position_m or 0.0) > cfg.position_tol_m
            or (self.yaw_deg or 0.0) > cfg.yaw_tol_deg
            or (self.shape_m or 0.0) > cfg.shape_tol_m
        )

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind}
        for k in ("position_m", "yaw_deg", "shape_m"):
            v = getattr(self, k)
            if v is not None:
                d[k] = round(float(v), 4)
        return d


@dataclass(frozen=True)
class Candidate:
    """One parameter of one object scaled by ``factor``: ``before`` -> ``value``."""

    object_name: str
    parameter: str  # "friction", "mass_kg", "material.friction", "material.youngs_modulus_pa", ...
    factor: float
    before: float
    value: float


@dataclass(frozen=True, eq=False)
class Identification:
    """What one identification compared, tried and chose (``to_json`` is attempt_N/identification.json)."""

    errors_before: dict[str, ObjectError]
    score_before: float
    disagrees: bool
    tried: tuple[
        tuple[Candidate, float, dict[str, ObjectError], str | None], ...
    ] = ()  # (candidate, score, errors, failure)
    chosen: Candidate | None = None
    score_after: float | None = None
    seconds: float = 0.0
    reason: str = ""
    config: IdentifyConfig = field(default_factory=IdentifyConfig)
    ignored: tuple[str, ...] = ()  # objects whose error no candidate changed: left out of the scores

    @property
    def fitted(self) -> dict[str, dict[str, float]]:
        """Scene object name -> {parameter: value} to carry into the next scene (empty when nothing was kept)."""
        c = self.chosen
        return {} if c is None else {c.object_name: {c.parameter: c.value}}

    def to_json(self) -> dict[str, Any]:
        cfg = self.config
        return {
            "thresholds": {
                "position_tol_m": cfg.position_tol_m,
                "yaw_tol_deg": cfg.yaw_tol_deg,
                "shape_tol_m": cfg.shape_tol_m,
                "min_improvement": cfg.min_improvement,
                "max_rollouts": cfg.max_rollouts,
                "continue_rollouts": cfg.continue_rollouts,
            },
            "disagrees": self.disagrees,
            "errors_before": {k: e.to_json() for k, e in self.errors_before.items()},
            "score_before": _round(self.score_before),
            "ignored": list(self.ignored),
            "candidates": [
                {
                    "object": c.object_name,
                    "parameter": c.parameter,
                    "factor": c.factor,
                    "from": _round(c.before),
                    "to": _round(c.value),
                    "score": _round(s),
                    "errors": {k: e.to_json() for k, e in errs.items()},
                    "failure": failure,
                }
                for c, s, errs, failure in self.tried
            ],
            "chosen": None
            if self.chosen is None
            else {
                "object": self.chosen.object_name,
                "parameter": self.chosen.parameter,
                "factor": self.chosen.factor,
                "from": _round(self.chosen.before),
                "to": _round(self.chosen.value),
            },
            "score_after": _round(self.score_after) if self.score_after is not None else None,
            "fitted": self.fitted,
            "seconds": round(self.seconds, 3),
            "reason": self.reason,
        }

    def summary(self) -> dict[str, Any]:
        """The demo JSON's line for this attempt."""
        return {
            "disagrees": self.disagrees,
            "score_before": _round(self.score_before),
            "score_after": _round(self.score_after) if self.score_after is not None else None,
            "candidates": len(self.tried),
            "fitted": self.fitted,
            "reason": self.reason,
        }


def _round(v: float) -> float | None:
    return round(float(v), 4) if math.isfinite(v) else None


# --- errors ----------------------------------------------------------------------------------------------------
def _yaw_period_deg(obj: RigidObject) -> float | None:
    """The yaw symmetry of an upright shape (None: yaw not compared)."""
    if obj.shape != "box":
        return None
    sx, sy = obj.size_m[:2]
    return 90.0 if abs(sx - sy) <= 0.15 * max(sx, sy) else 180.0


def _long_side_yaw_deg(quat_wxyz: Sequence[float] | np.ndarray, size_m: Sequence[float]) -> float:
    """Yaw (degrees) of the footprint's long side: perception may name either side "x"."""
    _, _, yaw = geo.quat_to_rpy(np.asarray(quat_wxyz, float))
    return math.degrees(yaw) + (90.0 if size_m[1] > size_m[0] else 0.0)


def _angle_diff_deg(a: float, b: float, period: float) -> float:
    d = (a - b) % period
    return float(min(d, period - d))


def outcome_errors(scene: SceneSpec, predicted: Snapshot, observed: SceneSpec) -> dict[str, ObjectError]:
    """Per object of ``scene`` (not fixed) present in both the simulated final snapshot and the observed scene."""
    out: dict[str, ObjectError] = {}
    seen_rigid = {o.name: o for o in observed.objects}
    seen_def = {d.name: d for d in observed.deformables}
    for o in scene.objects:
        snap, obs = predicted.objects.get(o.name), seen_rigid.get(o.name)
        if o.fixed or snap is None or obs is None:
            continue
        pos = float(np.linalg.norm(np.asarray(snap.position_m) - np.asarray(obs.pose.position)))
        period = _yaw_period_deg(o)
        yaw = None
        if period is not None:
            yaw = _angle_diff_deg(
                _long_side_yaw_deg(snap.quat_wxyz, o.size_m), _long_side_yaw_deg(obs.pose.quat_wxyz, obs.size_m), period
            )
        out[o.name] = ObjectError(o.name, "rigid", position_m=pos, yaw_deg=yaw)
    for d in scene.deformables:
        snap, obs_d = predicted.objects.get(d.name), seen_def.get(d.name)
        if snap is None or obs_d is None:
            continue
        P = snap.particles_m if snap.particles_m is not None else snap.keypoints_m
        if P is None or len(P) == 0:
            continue
        shape = chamfer_distance_m(np.asarray(P, float), obs_d.points, max_points=2000)
        out[d.name] = ObjectError(d.name, "deformable", shape_m=shape)
    return out


def total_score(errors: dict[str, ObjectError], cfg: IdentifyConfig) -> float:
    return float(sum(e.score(cfg) for e in errors.values()))


# --- candidates ------------------------------------------------------------------------------------------------
def _parameters(scene: SceneSpec, name: str) -> list[tuple[str, float]]:
    for o in scene.objects:
        if o.name == name:
            return [("friction", o.friction), ("mass_kg", o.mass_kg)]
    for d in scene.deformables:
        if d.name == name:
            m = d.material
            if d.solver == "pd":
                return [("material.friction", m.friction), ("material.youngs_modulus_pa", m.youngs_modulus_pa)]
            second = (
                ("material.yield_stress_pa", m.yield_stress_pa)
                if m.yield_stress_pa is not None
                else ("material.friction", m.friction)
            )
            return [("material.youngs_modulus_pa", m.youngs_modulus_pa), second]
    return []


def _clamp(parameter: str, value: float) -> float:
    from simpact.perception.physics import RANGES

    lo, hi = RANGES.get(parameter.removeprefix("material."), (0.0, math.inf))
    return float(min(max(value, lo), hi))


def involved_objects(
    scene: SceneSpec,
    initial: Snapshot,
    predicted: Snapshot,
    observed: SceneSpec,
    errors: dict[str, ObjectError],
    cfg: IdentifyConfig,
) -> list[str]:
    """Objects whose parameters are varied, largest error first (see the module docstring)."""
    seen = {o.name: np.asarray(o.pose.position) for o in observed.objects}
    seen.update({d.name: d.points.mean(0) for d in observed.deformables})
    names = []
    for name, e in errors.items():
        start = initial.objects.get(name)
        end = predicted.objects.get(name)
        moved = 0.0
        if start is not None and end is not None:
            p0 = np.asarray(start.position_m)
            moved = max(
                float(np.linalg.norm(np.asarray(end.position_m) - p0)),
                float(np.linalg.norm(seen[name] - p0)) if name in seen else 0.0,
            )
        if e.over(cfg) or moved > cfg.moved_m:
            names.append(name)
    return sorted(names, key=lambda n: -errors[n].score(cfg))


def candidates(scene: SceneSpec, involved: Sequence[str], cfg: IdentifyConfig) -> list[Candidate]:
    """Factor by factor (the nearest first), each involved object's parameters; at most ``max_rollouts``."""
    out: list[Candidate] = []
    seen: set[tuple[str, str, float]] = set()
    for f in cfg.factors:
        for name in involved:
            for param, before in _parameters(scene, name):
                v = _clamp(param, before * f)
                if math.isclose(v, before, rel_tol=1e-6) or (name, param, round(v, 9)) in seen:
                    continue  # clamped back onto a value already tried
                seen.add((name, param, round(v, 9)))
                out.append(Candidate(name, param, f, float(before), v))
    return out[: cfg.max_rollouts]


def continuation(first: Candidate, cfg: IdentifyConfig, tried: set[tuple[str, str, float]]) -> list[Candidate]:
    """The second round: ``first``'s parameter scaled by its factor squared, cubed, ... (clamped; a value tried or
    clamped back onto one already is skipped), at most ``continue_rollouts``."""
    out: list[Candidate] = []
    previous = first.value
    for k in range(2, 2 + cfg.continue_rollouts):
        f = first.factor**k
        v = _clamp(first.parameter, first.before * f)
        if math.isclose(v, previous, rel_tol=1e-9):
            break  # at the end of the parameter's range
        previous = v
        key = (first.object_name, first.parameter, round(v, 9))
        if key not in tried:
            tried.add(key)
            out.append(Candidate(first.object_name, first.parameter, f, first.before, v))
    return out


def apply_parameters(scene: SceneSpec, values: dict[str, dict[str, float]]) -> SceneSpec:
    """``scene`` with the given parameters set (object name -> {parameter: value}); unknown names are ignored."""
    if not values:
        return scene

    def rigid(o: RigidObject) -> RigidObject:
        upd = {k: v for k, v in values.get(o.name, {}).items() if k in ("friction", "mass_kg")}
        return o.model_copy(update=upd) if upd else o

    def deformable(d: DeformableObject) -> DeformableObject:
        upd = {k.removeprefix("material."): v for k, v in values.get(d.name, {}).items() if k.startswith("material.")}
        if not upd:
            return d
        material = d.material.model_validate({**d.material.model_dump(), **upd})  # validated: in the model's ranges
        return d.model_copy(update={"material": material})

    return scene.model_copy(
        update={
            "objects": tuple(rigid(o) for o in scene.objects),
            "deformables": tuple(deformable(d) for d in scene.deformables),
        }
    )


# --- the identification ----------------------------------------------------------------------------------------
def identify(
    scene: SceneSpec,
    waypoints: Sequence[Waypoint],
    predicted: Rollout,
    observed: SceneSpec,
    config: IdentifyConfig | None = None,
    *,
    workers: int = 0,
    start_method: StartMethod = "forkserver",
) -> Identification:
    """Compare ``predicted`` (the rollout of ``waypoints`` in ``scene``) with ``observed`` (the scene perceived after
    executing them) and, where they disagree, fit one parameter by a few parallel rollouts (module docstring)."""
    from simpact.planning.rollouts import run_scenes

    cfg = config or IdentifyConfig()
    t0 = time.perf_counter()
    errors = outcome_errors(scene, predicted.final, observed)
    before = total_score(errors, cfg)
    disagrees = any(e.over(cfg) for e in errors.values())
    if not errors:
        return Identification(
            errors, before, False, seconds=time.perf_counter() - t0, reason="no object to compare", config=cfg
        )
    if not disagrees:
        return Identification(
            errors,
            before,
            False,
            seconds=time.perf_counter() - t0,
            reason="prediction and observation agree within the thresholds",
            config=cfg,
        )
    involved = involved_objects(scene, predicted.initial, predicted.final, observed, errors, cfg)
    cands = candidates(scene, involved, cfg)
    if not cands:
        return Identification(
            errors, before, True, seconds=time.perf_counter() - t0, reason="no parameter to vary", config=cfg
        )

    def simulate(batch: list[Candidate]) -> list[tuple[Candidate, float, dict[str, ObjectError], str | None]]:
        scenes = [apply_parameters(scene, {c.object_name: {c.parameter: c.value}}) for c in batch]
        rollouts = run_scenes(
            scenes, waypoints, RecordOptions(screenshots=False), workers=workers, start_method=start_method
        )
        out = []
        for c, r in zip(batch, rollouts, strict=True):
            errs = outcome_errors(scene, r.final, observed)
            out.append((c, total_score(errs, cfg) if r.ok else math.inf, errs, r.failure))
        return out

    def explained(tried):
        """(scores over the objects some candidate changes, those objects' score before, the others' names). An
        error no candidate moves (an object the solver keeps static, or one re-perception put elsewhere under the
        same name) is evidence for no parameter, and would only hide a real improvement of the others."""
        finite = [errs for _, sc, errs, _ in tried if math.isfinite(sc)]
        constant = tuple(
            sorted(
                n
                for n, e in errors.items()  # (nothing is, when every candidate diverged)
                if finite and all(abs(errs[n].score(cfg) - e.score(cfg)) < 1e-6 for errs in finite if n in errs)
            )
        )
        rescored = [
            (c, sum(x.score(cfg) for n, x in errs.items() if n not in constant) if math.isfinite(sc) else sc, errs, f)
            for c, sc, errs, f in tried
        ]
        return rescored, sum(e.score(cfg) for n, e in errors.items() if n not in constant), constant

    raw = simulate(cands)
    tried, before_explained, ignored = explained(raw)
    first = min(tried, key=lambda t: t[1])
    if first[1] < before_explained and (
        more := continuation(first[0], cfg, {(c.object_name, c.parameter, round(c.value, 9)) for c in cands})
    ):
        raw += simulate(more)  # the second round's rollouts run in parallel, as the first's
        tried, before_explained, ignored = explained(raw)
    before = before_explained
    if before <= 0:
        return Identification(
            errors,
            before,
            True,
            tuple(tried),
            seconds=time.perf_counter() - t0,
            reason="no candidate changes the compared outcome: the parameters are kept",
            config=cfg,
            ignored=ignored,
        )
    # Of the candidates that cut the score enough and lie within one tolerance (a score of 1) of the best, the
    # smallest change: where the outcome hardly depends on a parameter any more (a pushed box stops where the
    # pusher leaves it for any friction above about 0.7, give or take a centimetre) the evidence does not ask for
    # the far end of the range.
    top = min(t[1] for t in tried)
    good = [t for t in tried if t[1] <= min(top + 1.0, (1.0 - cfg.min_improvement) * before)]
    best = min(good, key=lambda t: (abs(math.log(t[0].factor)), t[1])) if good else min(tried, key=lambda t: t[1])
    if good:
        chosen, after = best[0], best[1]
        reason = (
            f"{chosen.object_name} {chosen.parameter} {chosen.before:.4g} -> {chosen.value:.4g} cuts the "
            f"score {before:.2f} -> {after:.2f}"
        )
    else:
        chosen, after = None, None
        reason = (
            f"no candidate cuts the score by {cfg.min_improvement:.0%} (best {best[1]:.2f} against "
            f"{before:.2f}): the parameters are kept"
        )
    if ignored:
        reason += f" (left out of the score, as no candidate changes them: {', '.join(ignored)})"
    return Identification(
        errors, before, True, tuple(tried), chosen, after, time.perf_counter() - t0, reason, cfg, ignored
    )
