"""The paper's seven task worlds; importing this package registers them."""

from simpact.lab.tasks import non_toppling_push  # noqa: F401
from simpact.lab.tasks import sweeping  # noqa: F401
from simpact.lab.tasks import shape_rope  # noqa: F401
from simpact.lab.tasks import shape_dough  # noqa: F401
