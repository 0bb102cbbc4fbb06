"""Perception: one RGB-D observation and an instruction to a SceneSpec (the paper's CreateSim), on the CPU."""

from simpact.perception.objects import ObjectQuery, ObjectsAnswer
from simpact.perception.physics import physical_parameters
from simpact.perception.pipeline import PerceivedScene, PerceptionConfig, perceive, write_scene_dir
from simpact.perception.segment import FoundationSegmenter, Segment, Segmenter, TabletopSegmenter

__all__ = [
    "FoundationSegmenter",
    "ObjectQuery",
    "ObjectsAnswer",
    "PerceivedScene",
    "PerceptionConfig",
    "Segment",
    "Segmenter",
    "TabletopSegmenter",
    "perceive",
    "physical_parameters",
    "write_scene_dir",
]
