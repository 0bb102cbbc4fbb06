"""The paper's seven task worlds; importing this package registers them."""

from simpact.lab.tasks import (
    non_toppling_push,  # noqa: F401
    shape_dough,  # noqa: F401
    shape_rope,  # noqa: F401
    sweeping,  # noqa: F401
)
