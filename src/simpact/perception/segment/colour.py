"""Colour: CIE Lab, the named colours (several shades per word) and the distances that compare them."""

from __future__ import annotations

import numpy as np


# --- colour --------------------------------------------------------------------------------------------------
def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB (..., 3) in 0..255 or 0..1 floats to CIE Lab (D65)."""
    c = np.asarray(rgb, float)
    if c.max(initial=0) > 1.0:
        c = c / 255.0
    c = np.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)
    M = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = c @ M.T / np.array([0.9505, 1.0, 1.089])
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16 / 116)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1)


# Standard named colours, sRGB 0..255 as published: the CSS Color Module Level 4 named colours (W3C, section 6.1,
# https://www.w3.org/TR/css-color-4/#named-colors; the X11 names as the web fixed them), and one entry of the xkcd
# colour survey (https://xkcd.com/color/rgb.txt, CC0), since CSS names no dark brown.
STANDARD_COLOURS: dict[str, tuple[int, int, int]] = {
    "white": (255, 255, 255),
    "whitesmoke": (245, 245, 245),
    "ghostwhite": (248, 248, 255),
    "snow": (255, 250, 250),
    "ivory": (255, 255, 240),
    "black": (0, 0, 0),
    "gray": (128, 128, 128),
    "dimgray": (105, 105, 105),
    "darkgray": (169, 169, 169),
    "silver": (192, 192, 192),
    "red": (255, 0, 0),
    "darkred": (139, 0, 0),
    "firebrick": (178, 34, 34),
    "crimson": (220, 20, 60),
    "hotpink": (255, 105, 180),
    "deeppink": (255, 20, 147),
    "palevioletred": (219, 112, 147),
    "orange": (255, 165, 0),
    "darkorange": (255, 140, 0),
    "coral": (255, 127, 80),
    "yellow": (255, 255, 0),
    "gold": (255, 215, 0),
    "green": (0, 128, 0),
    "darkgreen": (0, 100, 0),
    "forestgreen": (34, 139, 34),
    "seagreen": (46, 139, 87),
    "mediumseagreen": (60, 179, 113),
    "limegreen": (50, 205, 50),
    "blue": (0, 0, 255),
    "mediumblue": (0, 0, 205),
    "royalblue": (65, 105, 225),
    "dodgerblue": (30, 144, 255),
    "cornflowerblue": (100, 149, 237),
    "steelblue": (70, 130, 180),
    "purple": (128, 0, 128),
    "rebeccapurple": (102, 51, 153),
    "mediumpurple": (147, 112, 219),
    "darkmagenta": (139, 0, 139),
    "violet": (238, 130, 238),
    "darkviolet": (148, 0, 211),
    "blueviolet": (138, 43, 226),
    "brown": (165, 42, 42),
    "saddlebrown": (139, 69, 19),
    "sienna": (160, 82, 45),
    "chocolate": (210, 105, 30),
    "peru": (205, 133, 63),
    "beige": (245, 245, 220),
    "tan": (210, 180, 140),
    "wheat": (245, 222, 179),
    "cyan": (0, 255, 255),
    "darkcyan": (0, 139, 139),
    "darkturquoise": (0, 206, 209),
    "xkcd:dark brown": (52, 28, 2),
}


# The colour words of object names ("pink bowl"), each with the standard shades a person calls by that word: its
# own keyword and its darker or deeper variants, so that a shaded surface finds one near it. The chromatic words
# leave out the pale tints (L* over 70 with CIE chroma under 30, as CSS "pink" itself, L* 84 and chroma 24): a
# grey surface in light reaches them.
# A material with a typical colour counts as a word too ("coffee": roasted beans are dark brown).
COLOUR_WORDS: dict[str, tuple[str, ...]] = {
    "white": ("white", "whitesmoke", "ghostwhite", "snow", "ivory"),
    "black": ("black",),
    "grey": ("gray", "dimgray", "darkgray", "silver"),
    "gray": ("gray", "dimgray", "darkgray", "silver"),
    "red": ("red", "darkred", "firebrick", "crimson"),
    "pink": ("hotpink", "deeppink", "palevioletred"),
    "orange": ("orange", "darkorange", "coral"),
    "yellow": ("yellow", "gold"),
    "green": ("green", "darkgreen", "forestgreen", "seagreen", "mediumseagreen", "limegreen"),
    "blue": ("blue", "mediumblue", "royalblue", "dodgerblue", "cornflowerblue", "steelblue"),
    "purple": ("purple", "rebeccapurple", "mediumpurple", "darkmagenta"),
    "violet": ("violet", "darkviolet", "blueviolet"),
    "brown": ("brown", "saddlebrown", "sienna", "chocolate", "peru"),
    "beige": ("beige", "tan", "wheat"),
    "cyan": ("cyan", "darkcyan", "darkturquoise"),
    "coffee": ("saddlebrown", "xkcd:dark brown"),
}


# Down-weight lightness: shading changes L much more than hue.
_LAB_WEIGHTS = np.array([0.35, 1.0, 1.0])


def colour_distance(lab_a: np.ndarray, lab_b: np.ndarray) -> np.ndarray:
    return np.linalg.norm((np.asarray(lab_a) - np.asarray(lab_b)) * _LAB_WEIGHTS, axis=-1)


def name_colour(name: str) -> np.ndarray | None:
    """Lab shades (S, 3) of the first colour word in an object name ("pink bowl"), or None."""
    for w in name.lower().replace("-", " ").split():
        if w in COLOUR_WORDS:
            return rgb_to_lab(np.array([STANDARD_COLOURS[s] for s in COLOUR_WORDS[w]], float) / 255.0)
    return None


def name_colours(name: str) -> list[np.ndarray]:
    """Lab shades of every colour word in an object name, in order ("red and blue peg": red's, then blue's)."""
    out = []
    for w in name.lower().replace("-", " ").split():
        if w in COLOUR_WORDS:
            out.append(rgb_to_lab(np.array([STANDARD_COLOURS[s] for s in COLOUR_WORDS[w]], float) / 255.0))
    return out


def named_colour_distance(shades_lab: np.ndarray, lab: np.ndarray) -> float:
    """Distance of a colour (Lab, 3) to the nearest of a colour word's shades (S, 3), as :func:`colour_distance`."""
    return float(np.min(colour_distance(np.atleast_2d(shades_lab), np.asarray(lab))))


MIN_HUE_CHROMA = 15.0  # below this CIE chroma a colour is greyish and its hue means nothing


def hue_difference_deg(lab_a: np.ndarray, lab_b: np.ndarray) -> np.ndarray:
    """Absolute difference (0..180) of the a*b* hue angles of Lab colours (..., 3): shading changes lightness and
    chroma, much less the hue."""
    a, b = np.asarray(lab_a, float), np.asarray(lab_b, float)
    d = np.degrees(np.arctan2(a[..., 2], a[..., 1]) - np.arctan2(b[..., 2], b[..., 1]))
    return np.abs((d + 180.0) % 360.0 - 180.0)
