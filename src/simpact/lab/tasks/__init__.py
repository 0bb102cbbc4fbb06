"""The paper's seven task worlds; importing this package registers them."""

from simpact.lab.tasks import non_toppling_push  # noqa: F401
from simpact.lab.tasks import bowl_stacking  # noqa: F401
from simpact.lab.tasks import pivoting  # noqa: F401
from simpact.lab.tasks import avoid_obstacle  # noqa: F401
