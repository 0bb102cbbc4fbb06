"""Errors between two estimates of a scene (``simpact.sim.measures.errors``), against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.sim.measures.distances import centerline_distance_m, chamfer_distance_m
from simpact.sim.measures.errors import footprint_side_error_m, match_objects, position_errors_m


def test_perceived_objects_are_matched_to_lab_bodies_by_initial_position_not_by_name():
    """Pairs form by increasing xy distance, each name once; an object more than 5 cm from every other is left out."""
    perceived = {
        "white_carton": (0.45, 0.0, 0.1),
        "other_carton_0": (0.56, -0.13, 0.1),
        "other_carton_1": (0.561, 0.13, 0.1),
        "mystery": (0.2, 0.3, 0.0),
    }
    lab = {
        "white_carton": (0.452, 0.003, 0.1),
        "carton_1": (0.56, 0.128, 0.1),
        "carton_2": (0.558, -0.131, 0.1),
        "distractor_0_green": (0.35, -0.25, 0.03),
    }
    assert match_objects(perceived, lab) == {
        "white_carton": "white_carton",
        "other_carton_0": "carton_2",
        "other_carton_1": "carton_1",
    }


def test_position_errors_are_3d_distances_of_the_names_both_sides_hold():
    """A 3-4-5 offset is 5 cm; a name only one side holds has no error."""
    errors = position_errors_m({"a": (0.5, 0.0, 0.1), "b": (0.0, 0.0, 0.0)}, {"a": (0.53, 0.04, 0.1), "c": (0, 0, 0)})
    assert errors == {"a": pytest.approx(0.05, abs=1e-12)}


def test_centreline_and_chamfer_distances_measure_shapes_in_metres():
    """A polyline shifted 1 cm is 1 cm away either way round, a cloud lifted 2 cm is 2 cm away, a block 1 cm shorter
    has a 5 mm side error."""
    s = np.linspace(0, 0.4, 30)
    a = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    assert centerline_distance_m(a, a[::-1] + [0, 0.01, 0]) == pytest.approx(0.01)  # either direction
    assert chamfer_distance_m(a, a + [0, 0, 0.02]) == pytest.approx(0.02)
    block = np.array([[x, y, 0.01] for x in np.linspace(0, 0.06, 13) for y in np.linspace(0, 0.04, 9)])
    assert footprint_side_error_m(block, block * [0.05 / 0.06, 1, 1]) == pytest.approx(0.005)  # 1 cm shorter
