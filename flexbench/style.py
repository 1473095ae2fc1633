"""One colour per controller, the same in every figure and in the Rerun view.

Built-in controllers have fixed colours (colour-blind-safe hues of the Okabe-Ito and Tol palettes);
any other name (a variant such as ``composite-2enc``, an import path, an entry point) gets a colour
from a second palette chosen by a stable hash of the name, so it is the same in every run and every
process. Every two colours of both palettes are at least :data:`MIN_DISTANCE` apart (CIE76 colour
difference in CIELAB), and the second palette's are dark enough to be seen as lines on white; where
the names drawn together are known, :func:`controller_colors` gives two plug-ins whose hashes meet
different colours of the second palette. Colours are RGB tuples of floats in [0, 1]; :func:`rgb255`
gives 0..255 integers.

Text: :func:`text_color` is a controller's colour darkened until it reads on white (WCAG contrast
>= 4.5), :func:`ink_on` the black or white that reads on a given background (a heat map's cell).
"""

from __future__ import annotations

import hashlib

__all__ = ["controller_color", "controller_colors", "rgb255", "hex_color", "REFERENCE_COLOR", "BUILTIN_COLORS",
           "PLUGIN_COLORS", "JOINT_STYLES", "MIN_DISTANCE", "lab", "delta_e", "contrast", "text_color", "ink_on"]


def _hex(h: str) -> tuple[float, float, float]:
    h = h.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]


#: Fixed colours of the built-in controllers.
BUILTIN_COLORS: dict[str, tuple[float, float, float]] = {
    "stochastic": _hex("#D55E00"),              # vermillion: the paper's scheme
    "composite": _hex("#0072B2"),               # blue
    "slow": _hex("#009E73"),                    # bluish green
    "rigid": _hex("#8C8C8C"),                   # grey
    "pd-gravity": _hex("#CC79A7"),              # reddish purple
    "pd-online-gravity": _hex("#882255"),       # wine
    "inverse-dynamics-pd": _hex("#E69F00"),     # orange
    "feedback-linearization": _hex("#56B4E9"),  # sky blue
    "torque-passivity": _hex("#117733"),        # dark green
    "input-shaping": _hex("#AA4499"),           # purple
    "mpc": _hex("#332288"),                     # indigo
    "policy": _hex("#000000"),                  # black
}

#: Colours of all other names (Tol's muted and dark, IBM's and ColorBrewer's hues), each at least
#: MIN_DISTANCE from every built-in colour and from each other, none lighter than L* = 75.
PLUGIN_COLORS: tuple[tuple[float, float, float], ...] = tuple(_hex(h) for h in (
    "#999933", "#661100", "#EE8866", "#CC6677", "#EE3377", "#222255", "#225555", "#666633",
    "#663333", "#648FFF", "#785EF0", "#8B4513", "#7570B3", "#66A61E", "#A6761D", "#E41A1C"))

#: The least CIE76 colour difference (Delta E*ab) between any two controller colours.
MIN_DISTANCE = 20.0

#: Colour of the desired path theta_d (dark grey; drawn dashed in figures).
REFERENCE_COLOR: tuple[float, float, float] = _hex("#404040")

#: Line styles that tell the joints of one controller apart (joint 1 solid, joint 2 dashed, ...).
JOINT_STYLES = ("-", "--", ":", "-.")


def controller_color(name: str) -> tuple[float, float, float]:
    """The colour of controller ``name`` (RGB floats in [0, 1]).

    Built-in names have fixed colours; a variant label ``base-suffix`` of a built-in controller is
    not treated as the built-in (variants must be told apart from their base), it gets a hashed one.
    """
    if name in BUILTIN_COLORS:
        return BUILTIN_COLORS[name]
    return PLUGIN_COLORS[_slot(name)]


def _slot(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "big") % len(PLUGIN_COLORS)


def controller_colors(names) -> dict[str, tuple[float, float, float]]:
    """The colours of the controllers ``names`` drawn together: :func:`controller_color`'s, except that
    a name whose hashed colour another name of the set (the first in sorted order) already has takes
    the next free colour of :data:`PLUGIN_COLORS` (so the result does not depend on the order)."""
    out, taken = {}, set()
    for name in sorted(set(names)):
        if name in BUILTIN_COLORS:
            out[name] = BUILTIN_COLORS[name]
            continue
        k = _slot(name)
        for step in range(len(PLUGIN_COLORS)):
            if (k + step) % len(PLUGIN_COLORS) not in taken:
                k = (k + step) % len(PLUGIN_COLORS)
                break
        taken.add(k)
        out[name] = PLUGIN_COLORS[k]
    return out


def _linear(color) -> list[float]:
    return [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in color]


def lab(color: tuple[float, float, float]) -> tuple[float, float, float]:
    """CIELAB (L*, a*, b*) of an sRGB colour (D65 white)."""
    r, g, b = _linear(color)
    xyz = (0.4124 * r + 0.3576 * g + 0.1805 * b, 0.2126 * r + 0.7152 * g + 0.0722 * b,
           0.0193 * r + 0.1192 * g + 0.9505 * b)
    f = [t ** (1 / 3) if t > 0.008856 else 7.787 * t + 16 / 116
         for t in (xyz[0] / 0.95047, xyz[1], xyz[2] / 1.08883)]
    return 116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])


def delta_e(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """CIE76 colour difference of two sRGB colours (Euclidean in CIELAB; ~2.3 is just noticeable)."""
    return sum((x - y) ** 2 for x, y in zip(lab(a), lab(b))) ** 0.5


def _luminance(color) -> float:
    r, g, b = _linear(color[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def contrast(a, b) -> float:
    """WCAG 2 contrast ratio of two sRGB colours, 1 (none) to 21 (black on white)."""
    hi, lo = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)


def text_color(color: tuple[float, float, float], background=(1.0, 1.0, 1.0),
               ratio: float = 4.5) -> tuple[float, float, float]:
    """``color`` darkened (its hue kept) until text in it reads on ``background`` (WCAG contrast >= ``ratio``)."""
    c = tuple(float(x) for x in color[:3])
    while contrast(c, background) < ratio:
        c = tuple(0.9 * x for x in c)
    return c  # type: ignore[return-value]


def ink_on(background) -> str:
    """``"k"`` or ``"w"``: the text colour of higher contrast on ``background`` (RGB or RGBA floats)."""
    return "k" if contrast((0.0, 0.0, 0.0), background) >= contrast((1.0, 1.0, 1.0), background) else "w"


def rgb255(color: tuple[float, float, float]) -> tuple[int, int, int]:
    """An RGB float colour as 0..255 integers (for Rerun)."""
    return tuple(int(round(255 * c)) for c in color)  # type: ignore[return-value]


def hex_color(color: tuple[float, float, float]) -> str:
    """``#rrggbb`` of an RGB float colour."""
    return "#" + "".join(f"{v:02x}" for v in rgb255(color))
