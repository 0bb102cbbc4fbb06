"""The segmenter's colour words hold standard colour values (CSS named colours), not copies of the lab's colours."""

from __future__ import annotations

import importlib
import pkgutil
import re

import numpy as np
import pytest

from simpact.perception.segment import (
    COLOUR_WORDS,
    STANDARD_COLOURS,
    name_colour,
    named_colour_distance,
    rgb_to_lab,
)

DEV_SEEDS = (0, 1, 2)  # lab seeds 0-99 are for development
SAME_COLOUR_ATOL = 0.02  # per sRGB channel (0..1): about 5 of 255, below any visible difference
NEUTRAL_WORDS = {"white", "black", "grey", "gray", "beige"}


def _colour_like(v) -> bool:
    a = np.asarray(v, dtype=object)
    if a.shape not in ((3,), (4,)):
        return False
    try:
        f = np.asarray(v, float)
    except (TypeError, ValueError):
        return False
    return bool(np.all((f >= 0) & (f <= 1)))


def _lab_palette_constants() -> list[tuple[str, np.ndarray]]:
    """Every colour constant of the lab's task modules: upper-case names with COLOUR in them or a bare colour word
    (PURPLE, PINK), holding an RGB(A) or a dict / list of them."""
    import simpact.lab.tasks as tasks

    out = []
    for m in pkgutil.iter_modules(tasks.__path__):
        mod = importlib.import_module(f"simpact.lab.tasks.{m.name}")
        for name, v in vars(mod).items():
            if not (re.fullmatch(r"[A-Z]+", name) or "COLOUR" in name or "COLOR" in name):
                continue
            items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list | tuple) else ()
            for k, c in [(None, v), *items]:
                if _colour_like(c):
                    out.append((f"{m.name}.{name}" + ("" if k is None else f"[{k}]"), np.asarray(c, float)[:3]))
    return out


def _lab_scene_colours() -> list[tuple[str, np.ndarray]]:
    """The rgba of everything the lab builds on a few development seeds: objects, table, and a world's own
    ``*_rgba`` attributes (the beans)."""
    from simpact.lab import make, names

    out = []
    for task in names():
        for seed in DEV_SEEDS:
            with make(task, seed) as world:
                out += [(f"{task}/{seed}/{o.name}", np.asarray(o.rgba[:3])) for o in world.scene.objects]
                out.append((f"{task}/{seed}/table", np.asarray(world.scene.table.rgba[:3])))
                out += [
                    (f"{task}/{seed}/{k}", np.asarray(v, float)[:3])
                    for k, v in vars(world).items()
                    if k.endswith("rgba") and _colour_like(v)
                ]
    return out


def test_the_lab_palette_is_found():
    """The collector sees the lab's colour constants (else the next test would pass vacuously)."""
    found = {n.split("[")[0] for n, _ in _lab_palette_constants()}
    assert {"sweeping.PURPLE", "bowl_stacking.PINK", "avoid_obstacle.ORANGE", "_common.DISTRACTOR_COLOURS"} <= found


@pytest.mark.parametrize("source", ["palette", "scenes"])
def test_no_colour_word_shade_equals_a_lab_colour(source):
    """No shade of any colour word is within 5/255 per channel of a lab palette constant or a built lab colour."""
    lab = _lab_palette_constants() if source == "palette" else _lab_scene_colours()
    assert len(lab) > 10
    for word, shades in COLOUR_WORDS.items():
        for s in shades:
            c = np.asarray(STANDARD_COLOURS[s], float) / 255.0
            same = [n for n, v in lab if np.all(np.abs(v - c) < SAME_COLOUR_ATOL)]
            assert not same, f"colour word {word!r} shade {s!r} {STANDARD_COLOURS[s]} is the lab's {same}"


def test_css_shades_are_the_published_values():
    """Every CSS shade matches Pillow's copy of the CSS Color 4 named-colour table (an independent transcription)."""
    from PIL import ImageColor

    for name, rgb in STANDARD_COLOURS.items():
        if not name.startswith("xkcd:"):
            assert ImageColor.getrgb(name) == rgb, name


def test_chromatic_words_leave_out_pale_tints_and_neutral_words_are_neutral():
    """No chromatic word has a pale tint (L* over 70 with CIE chroma under 30); white, black and grey have chroma
    under 10."""
    for word, shades in COLOUR_WORDS.items():
        lab = rgb_to_lab(np.array([STANDARD_COLOURS[s] for s in shades], float) / 255.0)
        chroma = np.hypot(lab[:, 1], lab[:, 2])
        if word in NEUTRAL_WORDS:
            assert word == "beige" or np.all(chroma < 10), (word, chroma)
        else:
            pale = (lab[:, 0] > 70) & (chroma < 30)
            assert not pale.any(), (word, [s for s, p in zip(shades, pale, strict=True) if p])


def test_a_colour_word_matches_its_own_darker_shade_better_than_a_neighbouring_colour():
    """A shaded pink (sRGB x 0.7) is nearer "pink" than "red" or "purple"; a shaded orange nearer "orange" than
    "yellow" or "red"."""
    for word, others, rgb in [
        ("pink", ("red", "purple"), STANDARD_COLOURS["hotpink"]),
        ("orange", ("yellow", "red"), STANDARD_COLOURS["darkorange"]),
    ]:
        shaded = rgb_to_lab(0.7 * np.asarray(rgb, float) / 255.0)
        d = named_colour_distance(name_colour(word), shaded)
        for o in others:
            assert d < named_colour_distance(name_colour(o), shaded), (word, o)
