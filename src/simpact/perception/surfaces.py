"""The surfaces in view and which one the objects stand on: the support, not the largest plane.

A scene may show the floor beside the table, bins on legs, a shelf above a table: several horizontal planes. Each is
found in turn by RANSAC among the points the earlier ones left (``fit_table_plane``), kept if it holds enough
points. The support is the one the robot's workspace reaches down to (its lowest reach a few centimetres above
the plane) with things standing on it inside the workspace; where more than one fits, the one with the most
points above it inside the workspace, and ``ambiguous`` says so, so that the VLM can be asked. A scene where no
plane fits the workspace is refused with the planes found listed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np
from pydantic import Field, ValidationError

from simpact.core.observation import Observation
from simpact.core.types import Frozen
from simpact.errors import PerceptionError, VLMError
from simpact.perception.segment import Plane, fit_table_plane
from simpact.vlm.protocol import VLMBackend, VLMRequest

MIN_FRACTION = 0.004  # of the valid points: a bin's floor seen past its walls is about 1 %
MAX_PLANES = 6
SAME_SURFACE_M = 0.02  # points this close to a plane found are that surface, not another
REACH_BELOW_M = 0.10  # the workspace may reach this far below a support (a margin under the table)
REACH_ABOVE_M = 0.05  # ... and must reach down to this height above it
OBJECT_BAND_M = (0.006, 0.3)  # points this high above a surface are things that may stand on it


@dataclass(frozen=True, eq=False)
class Surface:
    """A horizontal plane in view: its plane (world frame), its height at the workspace's centre, the share of the
    image's points on it, and how many points stand above it inside the workspace."""

    plane: Plane
    height_m: float
    fraction: float
    points_above: int

    def describe(self) -> str:
        return f"z = {self.height_m:+.3f} m ({self.fraction * 100:.0f} % of the view, {self.points_above} points above)"


@dataclass(frozen=True, eq=False)
class SupportChoice:
    """The surfaces found, the chosen support's index, and whether another one fits the workspace as well."""

    surfaces: tuple[Surface, ...]
    index: int
    ambiguous: bool
    fits: tuple[int, ...] = ()  # the surfaces the workspace reaches down to

    @property
    def support(self) -> Surface:
        return self.surfaces[self.index]


def find_surfaces(
    points: np.ndarray,
    *,
    up: np.ndarray | None = None,
    threshold_m: float = 0.005,
    max_tilt_deg: float = 10.0,
    seed: int = 0,
) -> list[Surface]:
    """The horizontal planes among ``points`` (N, 3), largest first; ``up`` is the world's up in the points' frame
    (world z by default). The first is exactly ``fit_table_plane``'s dominant plane; the others are parallel to
    it (gravity levels them all), so they are the peaks of the other points' heights along its normal, which
    finds a bin's floor seen past its walls where RANSAC's random triples would not. Heights and counts are
    filled by :func:`choose_support`."""
    P = np.asarray(points, float)
    P = P[np.all(np.isfinite(P), axis=1)]
    up_v = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float)
    try:
        first, inl = fit_table_plane(P, threshold_m, max_tilt_deg=max_tilt_deg, seed=seed, up=up_v)
    except PerceptionError:
        return []
    out = [Surface(first, 0.0, float(inl.mean()), 0)]
    n = first.normal
    h = P @ n
    # Its noisy fringe goes too (depth noise grows with distance), or a far floor comes back as several planes.
    rest = np.abs(h - first.offset_m) > SAME_SURFACE_M
    while len(out) < MAX_PLANES and rest.sum() >= 100:
        hr = h[rest]
        edges = np.arange(hr.min(), hr.max() + 2 * threshold_m, threshold_m)
        counts = np.histogram(hr, edges)[0]
        pair = counts[:-1] + counts[1:]  # a plane's points straddle a bin edge as often as not
        k = int(np.argmax(pair)) if len(pair) else 0
        near = rest & (h >= edges[k]) & (h < edges[min(k + 2, len(edges) - 1)])
        off = float(np.median(h[near])) if near.any() else float(np.median(hr))
        inl = rest & (np.abs(h - off) < threshold_m)
        frac = float(inl.sum()) / len(P)
        if frac < MIN_FRACTION:
            break
        r = h[inl] - off
        plane = Plane(n, off, frac, residual_m=1.4826 * float(np.median(np.abs(r))))
        out.append(Surface(plane, 0.0, frac, 0))
        rest &= np.abs(h - off) > SAME_SURFACE_M
    return out


def reaches(height_m: float, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether a workspace box (world-frame bounds) reaches down to a surface at ``height_m`` and spans above it,
    without reaching far below it (to the floor under the table)."""
    return height_m - REACH_BELOW_M <= lo[2] <= height_m + REACH_ABOVE_M and hi[2] >= height_m + 0.02


def choose_support(
    surfaces: list[Surface], points_world: np.ndarray, workspace_lo: np.ndarray, workspace_hi: np.ndarray
) -> SupportChoice:
    """The surface the objects stand on: one the workspace reaches down to, with the most points standing on it
    (``_standing_on``) inside the workspace's footprint. Raises ``PerceptionError`` listing the surfaces when
    none fits."""
    if not surfaces:
        raise PerceptionError("no horizontal surface found in the depth: check the depth image and T_world_cam")
    P = np.asarray(points_world, float)
    P = P[np.all(np.isfinite(P), axis=1)]
    lo, hi = np.asarray(workspace_lo, float), np.asarray(workspace_hi, float)
    inside = np.all((P[:, :2] >= lo[:2]) & (P[:, :2] <= hi[:2]), axis=1)
    centre = (lo[:2] + hi[:2]) / 2
    scored = [
        Surface(s.plane, float(s.plane.z_at(centre[None, :])[0]), s.fraction, _standing_on(s.plane, P[inside]))
        for s in surfaces
    ]
    fits = [i for i, s in enumerate(scored) if reaches(s.height_m, lo, hi)]
    if not fits:
        found = "; ".join(s.describe() for s in scored)
        raise PerceptionError(
            f"no surface in view fits the workspace (its lowest reach z = {lo[2]:+.3f} m): found {found}. The "
            "workspace (robot.json) must reach down to the surface the objects stand on"
        )
    best = max(fits, key=lambda i: (scored[i].points_above, scored[i].fraction))
    # Another plane that meets the workspace, is not the same surface seen twice (within 2 cm), is about as large
    # and has as much standing on it: the geometry cannot tell which one the objects stand on.
    rivals = [
        i
        for i in fits
        if i != best
        and abs(scored[i].height_m - scored[best].height_m) > 0.02
        and scored[i].points_above >= 0.5 * max(scored[best].points_above, 1)
        and scored[i].fraction >= 0.5 * scored[best].fraction  # a surface, not the top of a thing on one
    ]
    return SupportChoice(tuple(scored), best, bool(rivals), tuple(fits))


def _standing_on(plane: Plane, P: np.ndarray, cell_m: float = 0.02, threshold_m: float = 0.005) -> int:
    """How many points (N, 3) stand on ``plane``: above it by ``OBJECT_BAND_M`` and over its own points (their
    2 cm cells and the cells next to them), so that a lower plane does not count what stands on a higher one."""
    h = plane.height(P)
    on = np.abs(h) < threshold_m
    above = (h > OBJECT_BAND_M[0]) & (h < OBJECT_BAND_M[1])
    if not on.any() or not above.any():
        return 0
    cells = np.floor(P[:, :2] / cell_m).astype(np.int64)
    occupied = {(int(a), int(b)) for a, b in np.unique(cells[on], axis=0)}
    grown = {(a + i, b + j) for a, b in occupied for i in (-1, 0, 1) for j in (-1, 0, 1)}
    return int(sum((int(a), int(b)) in grown for a, b in cells[above]))


class SupportAnswer(Frozen):
    """The strict reply schema of the ``support`` question: the index of the surface the objects stand on."""

    reasoning: str = Field("", max_length=2000)
    surface: int = Field(ge=0, le=MAX_PLANES - 1)


def support_request(observation: Observation, choice: SupportChoice) -> VLMRequest:
    listed = [
        {
            "surface": i,
            "height_m": round(s.height_m, 3),
            "share_of_view": round(s.fraction, 3),
            "points_above_in_workspace": s.points_above,
        }
        for i, s in enumerate(choice.surfaces)
        if i in choice.fits
    ]
    text = (
        f"Instruction: '{observation.instruction}'.\n"
        "The depth image shows several horizontal surfaces at these heights (metres, world frame, z up):\n"
        f"{json.dumps(listed)}\n"
        "Which surface do the objects the instruction names stand on (a table top, a bin's or a shelf's floor, "
        "not the floor of the room beside it)? Answer with its 'surface' number."
    )
    return VLMRequest(
        role="support",
        system="You help a robot build a simulation of the scene in the image.",
        text=text,
        images=(observation.rgb,),
        schema=SupportAnswer,
        context={"instruction": observation.instruction, "surfaces": listed, "default": choice.index},
    )


def ask_support(observation: Observation, choice: SupportChoice, vlm: VLMBackend | None) -> SupportChoice:
    """``choice`` with the surface the VLM (or, without one, the offline stand-in) says the objects stand on;
    an answer naming a surface outside the workspace's reach keeps the geometric choice."""
    from simpact.perception.physics import fallback_answer

    req = support_request(observation, choice)
    answer: SupportAnswer | None = None
    if vlm is not None:
        try:
            reply = vlm.complete(req)
            answer = (
                reply.parsed
                if isinstance(reply.parsed, SupportAnswer)
                else SupportAnswer.model_validate_json(reply.text)
            )
        except (VLMError, ValidationError, ValueError):
            answer = None
    if answer is None:
        answer = fallback_answer(req, SupportAnswer)  # type: ignore[assignment]
    assert answer is not None
    if answer.surface not in choice.fits:
        return replace(choice, ambiguous=False)
    return replace(choice, index=answer.surface, ambiguous=False)
