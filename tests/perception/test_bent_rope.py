"""A rope laid in a U (its footprint rectangle square) still looks like a rope to the offline assignment.

Found on shape_rope development seed 3: after the first attempt the rope lay in a U beside its holder, and the
re-perception gave the query "rope" a 7-point crumb instead, since a U's footprint is no longer elongated.
"""

import numpy as np

from simpact.perception.objects import ObjectQuery
from simpact.perception.segment import Cluster, _shape_cost, min_area_rectangle

ROPE = ObjectQuery(name="rope", kind="deformable", role="manipulated")


def _cluster(points: np.ndarray) -> Cluster:
    _, size, _, hull = min_area_rectangle(points[:, :2])
    return Cluster(
        index=0,
        points_world=points,
        pixel_index=np.arange(len(points)),
        lab=np.zeros(3),
        height_m=float(points[:, 2].max()),
        footprint_area_m2=hull,
        rect_size_m=size,
        base_m=float(np.percentile(points[:, 2], 2)),
    )


def _u_rope(radius=0.006) -> np.ndarray:
    """Surface points of a 45 cm rope bent in a U of 9 cm radius with 10 cm legs, lying on the table."""
    t = np.linspace(0, np.pi, 120)
    arc = np.column_stack([0.09 * np.cos(t), 0.09 * np.sin(t)])
    legs = [np.column_stack([np.full(40, x), np.linspace(0, -0.1, 40)]) for x in (0.09, -0.09)]
    c = np.vstack([arc, *legs])
    rng = np.random.default_rng(0)
    pts = np.repeat(c, 6, axis=0) + rng.uniform(-radius, radius, (len(c) * 6, 2))
    return np.column_stack([pts, rng.uniform(0.0, 2 * radius, len(pts))])


def _box() -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.column_stack([rng.uniform(0, 0.08, 2000), rng.uniform(0, 0.09, 2000), rng.uniform(0.0, 0.048, 2000)])


def test_a_rope_bent_in_a_u_costs_as_little_as_a_straight_one_and_less_than_a_box():
    u = _cluster(_u_rope())
    assert u.elongation < 1.5  # the premise: by its rectangle a U is no longer long
    straight = _cluster(
        np.column_stack(
            [
                np.linspace(0, 0.45, 720),
                np.random.default_rng(2).uniform(-0.006, 0.006, 720),
                np.random.default_rng(3).uniform(0, 0.012, 720),
            ]
        )
    )
    assert _shape_cost(ROPE, u) < 0.1 and _shape_cost(ROPE, straight) < 0.1
    assert _shape_cost(ROPE, _cluster(_box())) > 0.8


def test_a_flat_mat_that_fills_its_footprint_is_no_rope_however_thin():
    rng = np.random.default_rng(4)
    mat = _cluster(np.column_stack([rng.uniform(0, 0.2, 4000), rng.uniform(0, 0.2, 4000), rng.uniform(0, 0.004, 4000)]))
    assert _shape_cost(ROPE, mat) > 0.8
