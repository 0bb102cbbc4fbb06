"""Segmentation: ``Segmenter.segment(observation, queries) -> tuple[Segment, ...]``.

The offline default, :class:`TabletopSegmenter`, needs no model: the table plane (``plane``), the points above it
linked into clusters between neighbours of similar colour (``clusters``), the robot's own points filtered out
(``robot_mask``), each cluster's support found (``supports``), then each query ("pink bowl") assigned to one cluster
by colour words (``colour``) and shape and size cues (``priors``, ``assign``); a plural query ("the other cartons")
takes every unclaimed cluster of its reference's class. A query that names a colour never takes a cluster of a
very different colour, so an object out of sight is reported missing, not matched to the wrong thing.
``foundation`` plugs in a text-prompted detector and a mask model instead. docs/perception.md has the details and
what was measured; this package re-exports every module's names.
"""

from __future__ import annotations

from simpact.perception.segment.assign import (
    assign,
)
from simpact.perception.segment.clusters import (
    Cluster,
    SegmenterConfig,
    TableScene,
    _voxel_components,
    min_area_rectangle,
    on_outline,
    table_outline,
)
from simpact.perception.segment.colour import (
    _LAB_WEIGHTS,
    COLOUR_WORDS,
    MIN_HUE_CHROMA,
    STANDARD_COLOURS,
    colour_distance,
    hue_difference_deg,
    name_colour,
    name_colours,
    named_colour_distance,
    rgb_to_lab,
)
from simpact.perception.segment.foundation import (
    Detector,
    FoundationSegmenter,
    MaskPredictor,
    _iou,
    load_grounded_sam2,
)
from simpact.perception.segment.plane import (
    _Z_UP,
    Plane,
    _svd_plane,
    fit_table_plane,
)
from simpact.perception.segment.priors import (
    NOUN_PRIORS,
    ROPE_WORDS,
    SizePrior,
    _bent_elongation,
    _shape_cost,
    is_rope_name,
    noun_prior,
    similar_class,
    size_excess,
)
from simpact.perception.segment.protocol import (
    Segment,
    Segmenter,
)
from simpact.perception.segment.robot_mask import (
    RobotComponents,
    _gripper_boxes,
    _in_boxes,
    grip_box,
    palm_top_z,
    robot_components,
    robot_points,
    robot_reason,
)
from simpact.perception.segment.supports import (
    container_low_pixels,
    free_below,
    mask_support,
    support_level,
)
from simpact.perception.segment.tabletop import (
    TabletopSegmenter,
    find_clusters,
)

__all__ = [
    "COLOUR_WORDS",
    "Cluster",
    "Detector",
    "FoundationSegmenter",
    "MIN_HUE_CHROMA",
    "MaskPredictor",
    "NOUN_PRIORS",
    "Plane",
    "ROPE_WORDS",
    "RobotComponents",
    "STANDARD_COLOURS",
    "Segment",
    "Segmenter",
    "SegmenterConfig",
    "SizePrior",
    "TableScene",
    "TabletopSegmenter",
    "_LAB_WEIGHTS",
    "_Z_UP",
    "_bent_elongation",
    "_gripper_boxes",
    "_in_boxes",
    "_iou",
    "_shape_cost",
    "_svd_plane",
    "_voxel_components",
    "assign",
    "colour_distance",
    "container_low_pixels",
    "find_clusters",
    "fit_table_plane",
    "free_below",
    "grip_box",
    "hue_difference_deg",
    "is_rope_name",
    "load_grounded_sam2",
    "mask_support",
    "min_area_rectangle",
    "name_colour",
    "name_colours",
    "named_colour_distance",
    "noun_prior",
    "on_outline",
    "palm_top_z",
    "rgb_to_lab",
    "robot_components",
    "robot_points",
    "robot_reason",
    "similar_class",
    "size_excess",
    "support_level",
    "table_outline",
]
