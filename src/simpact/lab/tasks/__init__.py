"""The paper's seven task worlds; importing this package registers them."""

from simpact.lab.tasks import (  # noqa: F401
    avoid_obstacle,
    bowl_stacking,
    non_toppling_push,
    pivoting,
    shape_dough,
    shape_rope,
    sweeping,
)
