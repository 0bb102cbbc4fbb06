"""Perception: one RGB-D observation and an instruction to a SceneSpec (the paper's CreateSim), on the CPU."""

from simpact.perception.objects import ObjectQuery, ObjectsAnswer, offline_objects_answer
from simpact.perception.physics import offline_physics_answer, physical_parameters
from simpact.perception.pipeline import PerceivedScene, PerceptionConfig, perceive, write_scene_dir
from simpact.perception.segment import FoundationSegmenter, Segment, Segmenter, TabletopSegmenter

__all__ = [
    "FoundationSegmenter", "ObjectQuery", "ObjectsAnswer", "PerceivedScene", "PerceptionConfig", "Segment",
    "Segmenter", "TabletopSegmenter", "offline_objects_answer", "offline_physics_answer", "perceive",
    "physical_parameters", "write_scene_dir",
]
