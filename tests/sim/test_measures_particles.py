"""Particle shape measures on hand-built point sets at and around their thresholds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.sim.measures.particles import dough_side_ratio, fraction_inside_box


def rect_points(a, b, yaw=0.0, n=20):
    u, v = np.meshgrid(np.linspace(-a / 2, a / 2, n), np.linspace(-b / 2, b / 2, n))
    c, s = math.cos(yaw), math.sin(yaw)
    P = np.stack([c * u.ravel() - s * v.ravel(), s * u.ravel() + c * v.ravel(), np.full(u.size, 0.01)], axis=1)
    return P + [0.5, 0.1, 0.0]


@pytest.mark.parametrize("a,b,ok", [(0.06, 0.04, True), (0.0605, 0.04, False), (0.05, 0.05, True)])
def test_side_ratio_of_rectangles_at_the_threshold(a, b, ok):
    """A turned rectangle's sides and ratio are recovered; 1.5 succeeds and 1.51 fails."""
    r = dough_side_ratio(rect_points(a, b, yaw=0.4))
    np.testing.assert_allclose([r["a_m"], r["b_m"]], [a, b], rtol=1e-9)
    assert r["success"] is ok
    np.testing.assert_allclose(r["rectangularity"], 1.0, rtol=1e-9)


def test_a_disc_has_ratio_one_and_rectangularity_pi_over_four():
    """A disc footprint: ratio 1 and hull/rectangle area pi/4 (to 1 %)."""
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    P = np.stack([0.03 * np.cos(t), 0.03 * np.sin(t), np.zeros_like(t)], axis=1)
    r = dough_side_ratio(P)
    np.testing.assert_allclose(r["ratio"], 1.0, rtol=1e-3)
    np.testing.assert_allclose(r["rectangularity"], math.pi / 4, rtol=1e-2)


def test_fraction_inside_a_turned_box_counts_the_inner_footprint_and_height():
    """Points inside the inner footprint and low enough count; walls, outside and high points do not."""
    yaw = math.pi / 6
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[0.0, 0.0, 0.0], [0.045, 0.0, 0.0], [0.055, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.1]])
    P = np.stack([0.5 + c * local[:, 0] - s * local[:, 1], c * local[:, 1] + s * local[:, 0], local[:, 2]], axis=1)
    f = fraction_inside_box(P, (0.5, 0.0), (0.1, 0.08), yaw, z_top=0.03, wall_thickness_m=0.004)
    assert f == pytest.approx(2 / 5)
