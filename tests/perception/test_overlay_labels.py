"""The perception overlay's labels read apart: each object's name and shape on its own dark box."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from simpact import lab
from simpact.perception.pipeline import perceive
from simpact.perception.scene_dir import render_overlay


def test_each_object_label_sits_on_a_dark_box_of_its_own():
    """Two bowls side by side get two separate black label boxes (the rendered scene has no pure black), so
    "blue_bowl (bowl)" cannot run into its neighbour or the image behind it."""
    with lab.make("bowl_stacking", 3) as world:
        obs = world.observe()
    perceived = perceive(obs)
    overlay = render_overlay(perceived)
    black = np.all(overlay == 0, axis=2)
    assert not np.all(obs.rgb == 0, axis=2).any()
    boxes, n = ndimage.label(black)
    big = [i for i in range(1, n + 1) if (boxes == i).sum() > 150]  # a label box, not a stray dark pixel
    assert len(big) >= len(perceived.scene.objects) == 2
