"""Every constant of the offline judge's gates and of its plans, in one place (documented in docs/offline_backend.md).

Lengths in metres, angles in degrees where the name ends in _DEG.
"""

from __future__ import annotations

from simpact.sim.gripper_geometry import JAWS, PALM_HALF_EXTENTS_M

# non_toppling_push (the paper: does not topple, aligned within +-2 cm of the row).
PUSH_TOPPLE_DEG = 15.0
PUSH_ALIGN_TOL_M = 0.02
# bowl_stacking: the pink bowl's centre inside the blue rim (minus this margin), above the blue bowl's bottom,
# upright, and released (gripper at least this open, and away from it).
BOWL_RIM_MARGIN_M = 0.005
BOWL_TILT_DEG = 25.0
RELEASED_WIDTH_M = 0.05
RELEASED_CLEARANCE_M = 0.02
# pivoting: "vertical" = the long axis within this many degrees of vertical (the lab allows 20: a margin of 3
# for the sim-to-lab gap), leaning on the support (the box's nearest point within this distance of the
# support's near face: touching), its foot on the table.
PIVOT_VERTICAL_DEG = 17.0
PIVOT_SUPPORT_GAP_M = 0.004
PIVOT_FOOT_Z_M = 0.008
# shape_rope: the paper's opening-ratio range (simpact.sim.measures.rope.U_RATIO_RANGE is the definition).
# shape_dough: footprint side ratio (long / short side of the minimum-area rectangle of the keypoints).
DOUGH_MAX_SIDE_RATIO = 1.5
# Default closing widths of the two squeezes: the first over the footprint's mean side, the second over the
# short side (a little under the sides, because the dough springs back).
DOUGH_FIRST_CLOSE = 0.72
DOUGH_SECOND_CLOSE = 0.95
# sweeping: the fraction of bean keypoints inside the box footprint ("all beans in the box").
SWEEP_MIN_FRACTION = 1.0
# Sweep strokes: the closed paddle SWEEP_PADDLE_CLEARANCE_M above the table (beans are 5-6 mm thick; the range that
# works is measured in docs/offline_backend.md), so the TCP is that plus the paddle's reach below it (the tool's
# geometry); the paddle's half width is the tool's too. The
# container (walls, floor step at the mouth, ramp, wings) is what perception measured (scene context
# "container"); the flank strokes start SWEEP_FUNNEL_LEAD_M beyond the wings' far ends and keep
# SWEEP_WALL_CLEAR_M from the side walls.
SWEEP_PADDLE_CLEARANCE_M = 0.003
SWEEP_Z_M = round(JAWS["paddle"].z_center_m + JAWS["paddle"].half_extents_m[2] + SWEEP_PADDLE_CLEARANCE_M, 6)
SWEEP_PADDLE_HALF_M = float(JAWS["paddle"].half_extents_m[0])
SWEEP_WALL_CLEAR_M = 0.003
SWEEP_FUNNEL_LEAD_M = 0.02
# avoid_obstacle: the bottle's base projects into the image's bottom-right quadrant (inset from the centre
# lines and the border) with a margin, no contact with the obstacle, which stays put, and upright.
AVOID_INSET_PX = 40.0
AVOID_MARGIN_PX = 20.0
AVOID_TILT_DEG = 12.0
AVOID_OBSTACLE_MOVE_M = 0.008
# A bowl's wall when the scene context gives none (the fingers straddle it at its middle).
ASSUMED_WALL_M = 0.006
# Plans keep the TCP this far inside every workspace limit.
WORKSPACE_MARGIN_M = 0.005

# The tool, from the simulated gripper's own geometry (simpact.sim.gripper_geometry, the Franka hand): the
# planner knows its robot, not the lab. Closed jaws reach FINGER_HALF_DEPTH_M ahead of the TCP across their
# width; the fingertips reach FINGERTIP_REACH_M beyond the TCP along the approach; a finger is FINGER_LENGTH_M long.
FINGER_HALF_DEPTH_M = float(JAWS["fingers"].half_extents_m[0])
FINGERTIP_REACH_M = float(JAWS["fingers"].z_center_m + JAWS["fingers"].half_extents_m[2])
FINGER_LENGTH_M = float(2 * JAWS["fingers"].half_extents_m[2])
# Generic clearances: fingertips this far above the table when pushing low, a moving tool this far from a face
# it approaches.
TABLE_CLEARANCE_M = 0.002
FACE_CLEARANCE_M = 0.005
# Pushing (non_toppling_push): start behind the target by half its depth along the push (room to build speed
# without a run-up into the row), and back off the same distance before lifting.
PUSH_STANDOFF_FRAC = 0.5
# Pivoting: the pinch approaches along the box, tilted down by PIVOT_APPROACH_DEG (a choice: steep enough for
# the lower fingertip to stay above the table at a 2 cm pinch height, shallow enough to hold the end face);
# the pads' centres one pad width in from the end and a quarter of the thickness below the top; the swing is
# tracked by a waypoint every PIVOT_ARC_STEP_DEG.
PIVOT_APPROACH_DEG = 35.0
PIVOT_ARC_STEP_DEG = 7.5

# ---- the generic strategies (push, pull, pick, place, stack, upright; docs/offline_backend.md) -----------------
# The widest the jaws open (simpact's convention: 0.1 m fully open; a world with a narrower hand maps it).
GRIPPER_MAX_OPEN_M = 0.1
# One finger's thickness along the jaw axis: the closed jaws are twice this thick (the tool's geometry).
FINGER_THICKNESS_M = float(2 * JAWS["fingers"].half_extents_m[1])
# A goal stated "to within T": simulation must land within GOAL_MARGIN_FRAC x T (a margin for the sim-to-world
# gap, as the pivot gate keeps 3 degrees). Without a stated tolerance: DEFAULT_TOLERANCE_M, or for an
# approximate distance ("about 10 cm") APPROX_TOLERANCE_FRAC of it (at least the default).
GOAL_MARGIN_FRAC = 0.5
DEFAULT_TOLERANCE_M = 0.03
APPROX_TOLERANCE_FRAC = 0.3
# Lifted: the object's lowest point this far above the table. Kept on the table: never higher than this above
# where it started.
LIFTED_M = 0.01
# On top of a support: the centre within ON_CENTRE_FRAC of the support's half footprint from its centre (in its
# frame; a real outcome: anywhere over its top face), the bottom within ON_GAP_M of the support's top; in a
# container: the centre inside its walls (less their thickness), the bottom below its rim. Either way the object
# rests (tilt below RESTING_TILT_DEG) and the gripper let go of it.
ON_CENTRE_FRAC = 0.5
ON_GAP_M = 0.01
RESTING_TILT_DEG = 20.0
# Upright: the long axis within UPRIGHT_TILT_DEG of vertical (a strict reading of "upright"), its foot within
# FOOT_Z_M of the table.
UPRIGHT_TILT_DEG = 4.0
FOOT_Z_M = 0.008
# Before the pitch the long axis is turned this many degrees off the forward axis, so the hand ends pointing ahead
# and to a side (chosen on ManiSkill's development seeds: pointing straight ahead, the Panda's IK fails past 75
# degrees of pitch; pointing sideways, the peg's side ends facing along y, where ManiSkill's upright test, an XYZ
# Euler angle, is singular and a plumb peg can fail it; 45 degrees reached every pose tried; docs/offline_backend.md).
UPRIGHT_TURN_DEG = 45.0
# The palm's half width across the jaw axis (the tool's geometry): a route keeps at least this from obstacles.
PALM_HALF_WIDTH_M = float(PALM_HALF_EXTENTS_M[0])
# A real outcome's object perceived this much taller than it is was seen in the air (perception fits a box from
# the table up): it is read by its top.
COLUMN_EXCESS_M = 0.01
# Routes around obstacles keep this much beyond the moved object's half extent and the hand's half width.
ROUTE_CLEARANCE_M = 0.015
