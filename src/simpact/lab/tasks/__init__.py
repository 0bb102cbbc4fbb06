"""The paper's seven task worlds. ``TASKS`` lists them; ``simpact.lab.registry`` registers that list once, on
first use, through the same ``register`` a third party calls. Importing a task module registers nothing."""

from simpact.lab.tasks.avoid_obstacle import AvoidObstacle
from simpact.lab.tasks.bowl_stacking import BowlStacking
from simpact.lab.tasks.non_toppling_push import NonTopplingPush
from simpact.lab.tasks.pivoting import Pivoting
from simpact.lab.tasks.shape_dough import ShapeDough
from simpact.lab.tasks.shape_rope import ShapeRope
from simpact.lab.tasks.sweeping import Sweeping

TASKS = (NonTopplingPush, BowlStacking, Pivoting, AvoidObstacle, ShapeRope, ShapeDough, Sweeping)

__all__ = [
    "TASKS",
    "AvoidObstacle",
    "BowlStacking",
    "NonTopplingPush",
    "Pivoting",
    "ShapeDough",
    "ShapeRope",
    "Sweeping",
]
