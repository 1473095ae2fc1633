"""The leaderboard's two figures: the scores per controller (bars) and the family x controller
success rates (a heat map).

Drawn with the conventions of :mod:`flexbench.report.figures` (its style, sizes and :func:`save`;
matplotlib imported on first use, not with the module): controllers in the leaderboard's order,
each in its :func:`flexbench.style.controller_colors` colour (labels in :func:`~flexbench.style.text_color`), its artists with the gid
``controller:<name>...`` (in the SVG too).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..scores import Standing
from ..style import controller_colors, ink_on, text_color
from .figures import TEXT_WIDTH, Drawn, _style

__all__ = ["scores_figure", "families_figure", "failures_figure", "SCORES_NAME", "FAMILIES_NAME", "FAILURES_NAME"]

SCORES_NAME, FAMILIES_NAME, FAILURES_NAME = "leaderboard_scores", "leaderboard_families", "leaderboard_failures"


def scores_figure(table: Sequence[Standing], families: Sequence[str], intervals=None) -> Drawn:
    """Robustness (solid) and performance (hatched) score of each controller, best at the top; with
    ``intervals`` (controller -> :class:`~flexbench.score_stats.Intervals`) their 95 % intervals as
    error bars."""
    n = len(table)
    with _style() as plt:
        fig, ax = plt.subplots(figsize=(TEXT_WIDTH, 0.9 + 0.34 * n))
        y = np.arange(n)[::-1].astype(float)       # rank 1 at the top
        h = 0.38
        colors = controller_colors(s.controller for s in table)
        for yi, s in zip(y, table):
            c = colors[s.controller]
            ax.barh(yi + h / 2, s.robustness, h, color=c, edgecolor=c, lw=0.6, gid=f"controller:{s.controller}:robustness")
            ax.barh(yi - h / 2, s.performance, h, color=(*c, 0.35), edgecolor=c, lw=0.6, hatch="////",
                    gid=f"controller:{s.controller}:performance")
            ivs = ((None, None) if intervals is None else
                   (intervals[s.controller].robustness, intervals[s.controller].performance))
            for off, v, iv in ((h / 2, s.robustness, ivs[0]), (-h / 2, s.performance, ivs[1])):
                right = v
                if iv is not None:
                    ax.errorbar(v, yi + off, xerr=[[max(v - iv[0], 0.0)], [max(iv[1] - v, 0.0)]], fmt="none",
                                ecolor="0.15", elinewidth=0.8, capsize=2, gid=f"controller:{s.controller}:interval")
                    right = max(v, iv[1])
                ax.text(right + 0.01, yi + off, f"{v:.3f}", va="center", ha="left", fontsize=6)
        ax.set_yticks(y, [f"{s.rank}. {s.controller}" for s in table])
        for label, s in zip(ax.get_yticklabels(), table):
            label.set_color(text_color(colors[s.controller]))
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
               "in the order of the leaderboard (by robustness, ties by performance); both from 0 (worst) to 1"
               + ("; error bars: bootstrap 95 % intervals (seeds and sweep points resampled)." if intervals is not None
                  else "."))
    return Drawn(SCORES_NAME, fig, caption, "Scores")


def failures_figure(table: Sequence[Standing], fails, causes: Sequence[str]) -> Drawn:
    """Failed episodes of each controller by cause (grouped horizontal bars, best ranked at the top)."""
    n, k = len(table), len(causes)
    with _style() as plt:
        fig, ax = plt.subplots(figsize=(TEXT_WIDTH, 0.9 + 0.42 * n))
        y = np.arange(n)[::-1].astype(float)
        h = 0.8 / k
        colors = controller_colors(s.controller for s in table)
        shades = [str(g) for g in np.linspace(0.15, 0.75, k)]
        for j, cause in enumerate(causes):
            vals = [fails.get(s.controller, {}).get(cause, 0) for s in table]
            ax.barh(y + 0.4 - h * (j + 0.5), vals, h, color=shades[j], label=cause, gid=f"cause:{cause}")
        ax.set_yticks(y, [f"{s.rank}. {s.controller}" for s in table])
        for label, s in zip(ax.get_yticklabels(), table):
            label.set_color(text_color(colors[s.controller]))
            label.set_fontweight("bold")
        ax.set_xlabel("failed episodes")
        ax.grid(axis="y", visible=False)
        fig.legend(loc="outside upper center", ncols=k)
    caption = ("Failed episodes of each controller (all scenarios) by the cause of failure: `status` (did not "
               "finish), `band` (outside the settling band after the motion), `ringing` (oscillation at the elastic "
               "modes above its threshold), `saturation` (commanded torque above its threshold); an episode that "
               "fails several counts under each.")
    return Drawn(FAILURES_NAME, fig, caption, "Failures by cause")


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
        colors = controller_colors(ctrls)
        for (i, j), v in np.ndenumerate(Z):
            cell = cmap(v / 100.0) if math.isfinite(v) else cmap.get_bad()
            ax.text(j, i, "—" if not math.isfinite(v) else f"{v:.0f}", ha="center", va="center", fontsize=6.5,
                    color=ink_on(cell))                       # black or white, by the cell's luminance
        # A strip of each controller's colour above its column: the colour key of the other figures.
        from matplotlib.patches import Rectangle

        for j, c in enumerate(ctrls):
            ax.add_patch(Rectangle((j - 0.5, -0.5 - 0.42), 1.0, 0.32, facecolor=colors[c], edgecolor="white",
                                   lw=0.8, clip_on=False, gid=f"controller:{c}"))
        ax.set_ylim(nf - 0.5, -0.95)
        ax.set_xticks(range(nc), [f"{s.rank}. {s.controller}" for s in table], rotation=35, ha="right",
                      rotation_mode="anchor")
        for label, c in zip(ax.get_xticklabels(), ctrls):
            label.set_color(text_color(colors[c]))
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
