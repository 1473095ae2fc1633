"""The leaderboard's two figures: the scores per controller (bars) and the family x controller
success rates (a heat map).

Drawn with the conventions of :mod:`flexbench.report.figures` (its style, sizes and :func:`save`;
matplotlib imported on first use, not with the module): controllers in the leaderboard's order,
each in its :func:`flexbench.style.controller_color`, its artists with the gid
``controller:<name>...`` (in the SVG too).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..scores import Standing
from ..style import controller_color
from .figures import TEXT_WIDTH, Drawn, _style

__all__ = ["scores_figure", "families_figure", "SCORES_NAME", "FAMILIES_NAME"]

SCORES_NAME, FAMILIES_NAME = "leaderboard_scores", "leaderboard_families"


def scores_figure(table: Sequence[Standing], families: Sequence[str]) -> Drawn:
    """Robustness (solid) and performance (hatched) score of each controller, best at the top."""
    n = len(table)
    with _style() as plt:
        fig, ax = plt.subplots(figsize=(TEXT_WIDTH, 0.9 + 0.34 * n))
        y = np.arange(n)[::-1].astype(float)       # rank 1 at the top
        h = 0.38
        for yi, s in zip(y, table):
            c = controller_color(s.controller)
            ax.barh(yi + h / 2, s.robustness, h, color=c, edgecolor=c, lw=0.6, gid=f"controller:{s.controller}:robustness")
            ax.barh(yi - h / 2, s.performance, h, color=(*c, 0.35), edgecolor=c, lw=0.6, hatch="////",
                    gid=f"controller:{s.controller}:performance")
            for off, v in ((h / 2, s.robustness), (-h / 2, s.performance)):
                ax.text(v + 0.01, yi + off, f"{v:.3f}", va="center", ha="left", fontsize=6)
        ax.set_yticks(y, [f"{s.rank}. {s.controller}" for s in table])
        for label, s in zip(ax.get_yticklabels(), table):
            label.set_color(controller_color(s.controller))
            label.set_fontweight("bold")
        ax.set_xlim(0, 1.08)
        ax.set_xticks(np.linspace(0, 1, 6))
        ax.set_ylim(-0.6, n - 0.4)
        ax.set_xlabel("score (0 = worst, 1 = best)")
        ax.grid(axis="y", visible=False)
        handles = [_bar_proxy("0.35", ""), _bar_proxy("0.35", "////")]
        labels = [f"robustness: mean success rate over the {len(families)} perturbation families",
                  "performance on the nominal scenario"]
        fig.legend(handles, labels, loc="outside upper center", ncols=2)
    caption = (f"Robustness score (solid: the equal-weight mean of the success rates of the {len(families)} "
               "perturbation families) and performance score (hatched: success × [1 − mean of the tanh-normalised "
               "tracking error, torque cost and torque smoothness] on the nominal scenario) of each controller, "
               "in the order of the leaderboard (by robustness, ties by performance); both from 0 (worst) to 1.")
    return Drawn(SCORES_NAME, fig, caption, "Scores")


def _bar_proxy(color, hatch: str):
    from matplotlib.patches import Patch

    c = color
    return Patch(facecolor=c if not hatch else "white", edgecolor=c, hatch=hatch, lw=0.6)


def families_figure(table: Sequence[Standing], families: Sequence[str]) -> Drawn:
    """Success rate (%) of each family (rows) and controller (columns, in leaderboard order)."""
    ctrls = [s.controller for s in table]
    Z = np.array([[100.0 * s.family_rate(f) for s in table] for f in families], dtype=float)
    nf, nc = Z.shape
    with _style() as plt:
        fig, ax = plt.subplots(figsize=(TEXT_WIDTH, 1.5 + 0.32 * nf + 0.06 * max(len(c) for c in ctrls)))
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
        im = ax.imshow(np.ma.masked_invalid(Z), cmap=cmap, vmin=0.0, vmax=100.0, aspect="auto",
                       extent=(-0.5, nc - 0.5, nf - 0.5, -0.5))
        for (i, j), v in np.ndenumerate(Z):
            ax.text(j, i, "—" if not math.isfinite(v) else f"{v:.0f}", ha="center", va="center", fontsize=6.5,
                    color="k" if not math.isfinite(v) or v > 55 else "w")
        # A strip of each controller's colour above its column: the colour key of the other figures.
        from matplotlib.patches import Rectangle

        for j, c in enumerate(ctrls):
            ax.add_patch(Rectangle((j - 0.5, -0.5 - 0.42), 1.0, 0.32, facecolor=controller_color(c), edgecolor="white",
                                   lw=0.8, clip_on=False, gid=f"controller:{c}"))
        ax.set_ylim(nf - 0.5, -0.95)
        ax.set_xticks(range(nc), [f"{s.rank}. {s.controller}" for s in table], rotation=35, ha="right",
                      rotation_mode="anchor")
        for label, c in zip(ax.get_xticklabels(), ctrls):
            label.set_color(controller_color(c))
            label.set_fontweight("bold")
        ax.set_yticks(range(nf), list(families))
        ax.set_ylabel("perturbation family")
        ax.tick_params(length=0)
        ax.grid(False)
        for side in ax.spines.values():
            side.set_visible(False)
        fig.colorbar(im, ax=ax, label="episodes that succeeded (%)", shrink=0.9, pad=0.02)
    caption = ("Success rate of each perturbation family (rows) for each controller (columns, in the order of the "
               "leaderboard, its colour on top): the percentage of the family's episodes — every scenario of its "
               "sweep, every seed — that finished within the success criterion; the robustness score is the mean "
               "of a column.")
    return Drawn(FAMILIES_NAME, fig, caption, "Success rate per family")
