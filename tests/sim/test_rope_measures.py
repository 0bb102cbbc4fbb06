"""The rope opening-ratio measure on hand-built centrelines, at and around the paper's [0.5, 2.0] range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.errors import ConfigError
from simpact.sim.measures.rope import is_u_shape, rope_metrics, rope_opening_ratio


def _box_u(width: float, depth: float, n: int = 31) -> np.ndarray:
    """A squared U: down one arm, across the bottom, up the other arm (ends on y = 0, bottom at y = -depth)."""
    corners = np.array([[0.0, 0.0], [0.0, -depth], [width, -depth], [width, 0.0]])
    pts = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        pts.extend(a + (b - a) * t for t in np.linspace(0, 1, n)[1:])
    return np.array(pts)


@pytest.mark.parametrize("width,depth", [(0.2, 0.1), (0.1, 0.1), (0.05, 0.1), (0.3, 0.05)])
def test_squared_u_ratio_is_width_over_depth(width, depth):
    """For a squared U the ratio is exactly opening width / arm depth."""
    m = rope_metrics(_box_u(width, depth))
    np.testing.assert_allclose([m["width_m"], m["depth_m"], m["ratio"]], [width, depth, width / depth], rtol=1e-12)
    np.testing.assert_allclose(m["length_m"], width + 2 * depth, rtol=1e-12)
    assert m["same_side"]


@pytest.mark.parametrize(
    "ratio,inside",
    [(0.49, False), (0.5, True), (0.51, True), (1.0, True), (1.99, True), (2.0, True), (2.01, False)],
)
def test_u_success_at_and_around_the_thresholds(ratio, inside):
    """is_u_shape accepts ratios in [0.5, 2.0] and rejects those just outside."""
    assert is_u_shape(_box_u(0.1 * ratio, 0.1)) is inside


def test_semicircle_has_ratio_two():
    """A half circle of radius r: opening 2r, depth r, ratio 2 (the upper edge of the U range)."""
    th = np.linspace(0, np.pi, 181)
    P = np.stack([np.cos(th), -np.sin(th), np.zeros_like(th)], axis=1) * 0.12
    np.testing.assert_allclose(rope_opening_ratio(P), 2.0, rtol=1e-9)


def test_straight_rope_has_infinite_ratio():
    """A straight rope has no depth: ratio inf, not a U."""
    P = np.stack([np.linspace(0.3, 0.9, 40), np.zeros(40), np.full(40, 0.005)], axis=1)
    assert math.isinf(rope_opening_ratio(P)) and not is_u_shape(P)


def test_hairpin_is_too_narrow_for_a_u():
    """A hairpin (arms 1 cm apart, 20 cm deep) has ratio 0.05, below the U range; ends touching give 0."""
    assert rope_opening_ratio(_box_u(0.01, 0.2)) == pytest.approx(0.05, rel=1e-9)
    th = np.linspace(0, 2 * np.pi, 100)
    closed = np.stack([np.sin(th), 1 - np.cos(th)], axis=1) * 0.1  # both ends at the origin
    m = rope_metrics(closed)
    assert (
        m["ratio"] == pytest.approx(0.0, abs=1e-12) and m["depth_m"] == pytest.approx(0.2, rel=1e-3) and not m["is_u"]
    )


def test_s_shape_crosses_the_chord_and_is_not_a_u():
    """An S lies on both sides of the chord through its ends: same_side is False, so it is no U."""
    s = np.linspace(0, 1, 101)
    P = np.stack([s * 0.2, 0.05 * np.sin(2 * np.pi * s)], axis=1)
    m = rope_metrics(P)
    assert not m["same_side"] and not is_u_shape(P)


def test_ratio_does_not_depend_on_placement_or_orientation():
    """Rotating and translating a U in the table plane leaves its ratio unchanged."""
    P = _box_u(0.15, 0.1)
    a = 0.7
    Rz = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    np.testing.assert_allclose(rope_opening_ratio(P @ Rz.T + [0.5, -0.2]), 1.5, rtol=1e-12)


def test_malformed_centreline_is_rejected_with_a_clear_error():
    """A single point or a flat list is a ConfigError naming the expected shape."""
    with pytest.raises(ConfigError, match=r"\(N, 2\) or \(N, 3\)"):
        rope_metrics(np.zeros((1, 3)))
