"""Figures for a paper, from results files alone (the only module of flexbench that uses matplotlib).

Every function here draws one figure and returns it as a :class:`Drawn` (the matplotlib figure, its
file stem and a caption saying what it shows); :func:`save` writes it as PNG (200 dpi), SVG and PDF
next to each other, atomically. matplotlib is imported on first use, not with the module, so that
commands that draw nothing start fast.

Conventions: sized for a two-column paper (text width 7 in, column width 3.4 in) at 8 pt; labels
in mathtext with units; one colour per controller from :func:`flexbench.style.controller_colors`
(the Rerun view uses the same), the reference theta_d dashed in :data:`flexbench.style.REFERENCE_COLOR`;
controllers overlaid on one axis, in the order of the suite; joints side by side. Each controller's
line carries the gid ``controller:<name>`` (in the SVG too).
"""

from __future__ import annotations

import io
import math
from collections import defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..results import atomic_write
from ..style import JOINT_STYLES, REFERENCE_COLOR, controller_color, controller_colors, ink_on, text_color
from . import fonts
from .aggregate import aggregate, axis_columns, base_scenario, controllers_in_order
from .labels import FAILED, axis_label, axis_symbol, metric_label, plain

__all__ = ["Drawn", "save", "close", "tracking_figure", "torque_figure", "robustness_figures", "iter_robustness_figures",
           "heatmap_figure",
           "spectrum_figure", "model_spectrum_figure", "identification_figures", "convergence_figure", "FORMATS",
           "PLANT_COLOR", "TEXT_WIDTH",
           "COLUMN_WIDTH"]

#: Width of a figure across both columns / one column of a paper (in).
TEXT_WIDTH, COLUMN_WIDTH = 7.0, 3.4
#: The files written for every figure.
FORMATS = ("png", "svg", "pdf")
_DPI = 200

_RC = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7, "ytick.labelsize": 7,
    "legend.fontsize": 7, "figure.titlesize": 9, "lines.linewidth": 1.1, "axes.linewidth": 0.6,
    "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5, "legend.frameon": False,
    "mathtext.fontset": "dejavusans", "figure.constrained_layout.use": True,
    # Reproducible files: the same data gives the same bytes (no dates, fixed SVG ids), and text in
    # the PDF stays text (Type 42 fonts).
    "svg.hashsalt": "flexbench", "pdf.fonttype": 42, "savefig.dpi": _DPI,
    # a report draws all its figures before its pool saves them (flexbench.report.saving): a board's
    # 30 sweeps are 30 open figures by design, not a leak to warn of
    "figure.max_open_warning": 0,
}
_METADATA = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}
#: Spread (max / min) of positive values above which an axis is logarithmic.
_LOG_SPREAD = 30.0
_MARKERS = ("o", "s", "^", "D", "v", "P")


@dataclass
class Drawn:
    """A drawn figure, not yet saved.

    Attributes
    ----------
    name : str
        File stem (``figures/<name>.png`` etc.).
    figure : matplotlib.figure.Figure
    caption : str
        One or two sentences for report.md: what the figure shows.
    label : str
        Its name in report.md (empty: the caller names it).
    """

    name: str
    figure: Any
    caption: str
    label: str = ""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def _style():
    plt = _plt()
    with plt.rc_context({**_RC, **fonts.rc()}):
        yield plt


def save(drawn: Drawn, fig_dir: Path) -> list[Path]:
    """Write ``drawn`` as ``fig_dir/<name>.png`` (200 dpi), ``.svg`` and ``.pdf``; close the figure.

    Returns
    -------
    list of Path
        The files, in the order of :data:`FORMATS`.
    """
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    with _style() as plt:
        try:
            for ext in FORMATS:
                buf = io.BytesIO()
                drawn.figure.savefig(buf, format=ext, dpi=_DPI, metadata=_METADATA[ext])
                path = fig_dir / f"{drawn.name}.{ext}"
                atomic_write(path, buf.getvalue())
                paths.append(path)
                # The layout is settled by the first format; the others reuse it. No layout engine at
                # all, not even matplotlib's placeholder for "none": with one, every format draws the
                # figure twice (once to lay it out). The same bytes in half the time.
                with plt.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
                    drawn.figure.set_layout_engine(None)
        finally:
            plt.close(drawn.figure)
    return paths


def close(drawn: Drawn) -> None:
    """Close ``drawn``'s figure without saving it (its memory is freed)."""
    _plt().close(drawn.figure)


def _spread(values) -> float:
    v = np.asarray([x for x in values if np.isfinite(x) and x > 0], dtype=float)
    return float(v.max() / v.min()) if v.size else 1.0


THETA, PHI, TAU = r"\theta", r"\phi", r"\tau"


def _joint(symbol: str, i: int, n: int) -> str:
    """``\\theta_{2}`` for joint 2 of several, ``\\theta`` for a single joint (mathtext, no $)."""
    return f"{symbol}_{{{i + 1}}}" if n > 1 else symbol


def _status(ep) -> str:
    if ep.status == "ok":
        return ""
    if not len(ep.t):
        return f" ({ep.status} at reset)"
    return f" ({ep.status} at {ep.t_end:.2f} s)"


def _controller_line(ax, ep, x, y, colors: dict, **kw):
    c = colors[ep.controller]
    # The largest excursions at the back, so that lines of small ones stay visible on top of them.
    peak = float(np.nanmax(np.abs(y))) if len(y) else 0.0
    zorder = 2.0 + 1.0 / (1.0 + peak) if np.isfinite(peak) else 2.0
    line, = ax.plot(x, y, color=c, gid=f"controller:{ep.controller}", zorder=zorder, **kw)
    if ep.status != "ok" and len(x):
        ax.plot(x[-1], y[-1], "x", color=c, ms=6, mew=1.5, gid=f"controller:{ep.controller}:end")
    return line


def _proxy(**style):
    """A legend entry that is not drawn (an artist outside every axes)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], **style)


def _legend_above(fig, handles, labels) -> None:
    """One legend above the panels, read row by row, as many columns as the figure's width allows."""
    per_row = max(1, int(fig.get_figwidth() / 1.15))
    ncols = min(len(labels), per_row)
    rows = math.ceil(len(labels) / ncols)
    # matplotlib fills a legend column by column: reorder so that it reads row by row.
    order = [r * ncols + c for c in range(ncols) for r in range(rows) if r * ncols + c < len(labels)]
    fig.legend([handles[k] for k in order], [labels[k] for k in order], loc="outside upper center", ncols=ncols)


def _motion_end(ax, episodes) -> None:
    t_m = next((ep.t_motion_end for ep in episodes if len(ep.t)), None)
    if t_m is not None:
        ax.axvline(t_m, color="0.5", ls=":", lw=0.8)


def tracking_figure(episodes: Sequence, name: str, what: str = "") -> Drawn:
    """Link angles with the reference (top) and tracking errors (bottom), all controllers overlaid.

    One column per joint. The error axis is logarithmic (|e|) when the controllers' peak errors
    differ by more than 30x, linear (signed e) otherwise.

    Parameters
    ----------
    episodes : sequence of Episode
        In suite order; one line per episode, in its controller's colour.
    name : str
        File stem.
    what : str
        What the episodes are, for the caption (e.g. "scenario `nominal`").
    """
    drawn = [ep for ep in episodes if len(ep.t)]
    n = drawn[0].theta.shape[1] if drawn else 1
    peaks = [float(np.abs(ep.e).max()) for ep in drawn]
    log = _spread(peaks) > _LOG_SPREAD
    colors = controller_colors(ep.controller for ep in episodes)
    with _style() as plt:
        fig, axes = plt.subplots(2, n, figsize=(COLUMN_WIDTH if n == 1 else TEXT_WIDTH, 3.9), sharex=True,
                                 squeeze=False)
        handles, labels = [], []
        for i in range(n):
            ax, ax_e = axes[0, i], axes[1, i]
            if drawn:
                ref, = ax.plot(drawn[0].t, drawn[0].theta_d[:, i], ls="--", color=REFERENCE_COLOR, lw=1.0,
                               gid="reference", zorder=3)
                if i == 0:
                    handles.append(ref)
                    labels.append(r"desired $\theta_d$")
            for ep in episodes:
                if not len(ep.t):
                    if i == 0:
                        handles.append(_proxy(color=colors[ep.controller]))
                        labels.append(ep.controller + _status(ep))
                    continue
                line = _controller_line(ax, ep, ep.t, ep.theta[:, i], colors)
                e = ep.e[:, i]
                _controller_line(ax_e, ep, ep.t, np.abs(e) if log else e, colors, lw=0.9)
                if i == 0:
                    handles.append(line)
                    labels.append(ep.controller + _status(ep))
            th, e_sym = _joint(THETA, i, n), _joint("e", i, n)
            ax.set_ylabel(f"${th}$ (rad)")
            if log:
                ax_e.set_yscale("log")
                if peaks:
                    ax_e.set_ylim(bottom=min(peaks) / 300, top=max(peaks) * 2)
                ax_e.set_ylabel(f"$|{e_sym}|$ (rad)")
            else:
                ax_e.set_ylabel(f"${e_sym}$ (rad)")
            ax_e.set_xlabel("$t$ (s)")
            if n > 1:
                ax.set_title(f"joint {i + 1}")
            for a in (ax, ax_e):
                _motion_end(a, drawn)
        _legend_above(fig, handles, labels)
    err = ("the tracking error |e| = |θ − θ_d| on a log scale (the controllers' errors differ by orders of "
           "magnitude)" if log else "the tracking error e = θ − θ_d")
    caption = (f"Link angle θ of each controller against the desired path θ_d (dashed), top, and {err}, bottom"
               + (f", {what}" if what else "") + "; the dotted vertical line marks the end of the motion t_m"
               + (", × the end of an episode that diverged or failed" if any(ep.status != "ok" for ep in drawn)
                  else "") + ".")
    return Drawn(name, fig, caption)


#: A controller whose peak is below 1/_ZOOM of a panel's largest is drawn again in a zoomed panel beneath it.
_ZOOM = 5.0


def _peak(y) -> float:
    y = np.abs(np.asarray(y, dtype=float))
    y = y[np.isfinite(y)]
    return float(y.max()) if y.size else 0.0


def zoomed(episodes: Sequence, series) -> list:
    """The episodes that a panel of ``series(ep)`` hides at its full scale: those whose peak is below
    1/5 of the largest peak (empty when none dominates)."""
    peaks = [_peak(series(ep)) for ep in episodes]
    top = max(peaks, default=0.0)
    small = [ep for ep, p in zip(episodes, peaks) if p < top / _ZOOM]
    return small if small and len(small) < len(episodes) else []


def _zoom_note(ax, names: Sequence[str], width_in: float) -> None:
    import textwrap

    # above the panel (covers no line), wrapped to its width (~18 characters of 6.5 pt per inch)
    text = textwrap.fill("zoom: " + ", ".join(names), max(20, int(18 * width_in)), break_on_hyphens=False)
    ax.set_title(text, loc="left", fontsize=6.5, color="0.25", pad=2.0)


def torque_figure(episodes: Sequence, name: str, limits: np.ndarray | None, what: str = "") -> Drawn:
    """Applied motor torque (top) with the torque limit, and spring deflection phi - theta (bottom).

    When some controllers dominate a quantity (the others' peaks below a fifth of theirs, e.g. one
    that saturates), a zoomed panel beneath it repeats the others on their own scale (gid
    ``zoom:tau`` / ``zoom:deflection``), so that none is hidden.

    Parameters
    ----------
    episodes : sequence of Episode
    name : str
    limits : ndarray, shape (n,), or None
        Torque limit of each motor (N m); None when unknown.
    what : str
        For the caption.
    """
    drawn = [ep for ep in episodes if len(ep.t)]
    n = drawn[0].theta.shape[1] if drawn else 1
    small_tau = zoomed(drawn, lambda ep: ep.tau)
    small_def = zoomed(drawn, lambda ep: ep.phi - ep.theta)
    colors = controller_colors(ep.controller for ep in drawn)
    rows = ["tau"] + (["zoom:tau"] if small_tau else []) + ["deflection"] + (["zoom:deflection"] if small_def else [])
    with _style() as plt:
        fig = plt.figure(figsize=(COLUMN_WIDTH if n == 1 else TEXT_WIDTH, 3.9 + 1.5 * (len(rows) - 2)))
        grid = fig.add_gridspec(len(rows), n)
        # the two full-scale panels first (figure.axes[0], [1] per joint), the zooms after them
        axes: dict[tuple[str, int], Any] = {}
        first = None
        for kinds in (("tau", "deflection"), ("zoom:tau", "zoom:deflection")):
            for i in range(n):
                for kind in kinds:
                    if kind in rows:
                        ax = fig.add_subplot(grid[rows.index(kind), i], sharex=first)
                        ax.set_gid(kind)
                        first = first or ax
                        axes[kind, i] = ax
        handles, labels = [], []
        for i in range(n):
            ax, ax_d = axes["tau", i], axes["deflection", i]
            for ep in drawn:
                line = _controller_line(ax, ep, ep.t, ep.tau[:, i], colors, lw=0.9)
                _controller_line(ax_d, ep, ep.t, ep.phi[:, i] - ep.theta[:, i], colors, lw=0.9)
                if i == 0:
                    handles.append(line)
                    labels.append(ep.controller + _status(ep))
            for ep in small_tau:
                _controller_line(axes["zoom:tau", i], ep, ep.t, ep.tau[:, i], colors, lw=0.9)
            for ep in small_def:
                _controller_line(axes["zoom:deflection", i], ep, ep.t, ep.phi[:, i] - ep.theta[:, i], colors, lw=0.9)
            if limits is not None and math.isfinite(limits[i]):
                for sign in (1, -1):
                    lim = ax.axhline(sign * limits[i], color="k", ls=":", lw=0.9, gid="torque-limit")
                ax.text(0.01, limits[i], f"±{limits[i]:g} N m", transform=ax.get_yaxis_transform(), ha="left",
                        va="top", fontsize=6, bbox=dict(facecolor="white", edgecolor="none", pad=0.5))
                if i == 0:
                    handles.append(lim)
                    labels.append("torque limit")
            tau, phi, th = _joint(TAU, i, n), _joint(PHI, i, n), _joint(THETA, i, n)
            for kind, label in (("tau", f"${tau}$ (N m)"), ("deflection", f"${phi} - {th}$ (rad)")):
                axes[kind, i].set_ylabel(label)
                if (f"zoom:{kind}", i) in axes:
                    z = axes[f"zoom:{kind}", i]
                    z.set_ylabel(label)
                    _zoom_note(z, [ep.controller for ep in (small_tau if kind == "tau" else small_def)],
                               fig.get_figwidth() / n)
            for (kind, j), a in axes.items():
                if j == i:
                    _motion_end(a, drawn)
                    if rows.index(kind) == len(rows) - 1:
                        a.set_xlabel("$t$ (s)")
                    else:
                        a.tick_params(labelbottom=False)
            if n > 1:
                ax.set_title(f"joint {i + 1}")
        _legend_above(fig, handles, labels)
    lim_text = ("the dotted lines are the torque limit, where the actuators saturate" if limits is not None
                else "the torque limit is unknown (the model could not be read)")
    zoom_text = ("; a panel marked zoom repeats, on its own scale, the controllers that the panel above it "
                 "hides (their peak below a fifth of the largest)" if small_tau or small_def else "")
    caption = ("Applied motor torque τ (after delay and saturation), top, and spring deflection φ − θ "
               "(the spring torque is (φ − θ)/ε), bottom" + (f", {what}" if what else "") + f"; {lim_text}"
               + zoom_text + ".")
    return Drawn(name, fig, caption)


_CURVE_METRICS = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "peak_torque",
                  "rms_deflection", FAILED)


def _failed(a: dict) -> float:
    return a["frac_diverged"] + a["frac_error"]


def _sweep(rows: Sequence[dict]):
    """Per base scenario: its rows, the axes that vary, the aggregates and each aggregate's axis values."""
    cols = axis_columns(rows)
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        groups[base_scenario(r["scenario"])].append(r)
    for base, rs in groups.items():
        axes = [c for c in cols if len({_point(r.get(c)) for r in rs if c in r}) > 1]
        if axes:
            first = {}
            for r in rs:
                first.setdefault(r["scenario"], r)
            aggs = aggregate(rs)
            yield base, rs, axes, [(a, {c: _point(first[a["scenario"]].get(c)) for c in axes}) for a in aggs]


def _point(v):
    """A sweep point as a set member: a per-joint list of values becomes a tuple."""
    return tuple(v) if isinstance(v, list) else v


#: Per-joint points with more values than this are labelled by their range over the joints.
_JOINTS_SPELLED = 2


def _text(v) -> str:
    """A sweep point as a tick label: ``0.5``; ``0.5/0.25`` for one value per joint of two; for more
    joints the range over them, ``0.076–0.32`` (seven values side by side are unreadable)."""
    if not isinstance(v, tuple):
        return f"{v:g}"
    if len(v) <= _JOINTS_SPELLED:
        return "/".join(f"{x:g}" for x in v)
    return f"{min(v):.2g}–{max(v):.2g}"


def _axis_text(axis: str, values: Sequence) -> str:
    """The swept axis's label, saying when its ticks are ranges over the joints."""
    wide = any(isinstance(v, tuple) and len(v) > _JOINTS_SPELLED for v in values)
    return axis_label(axis) + (" (per joint: min–max over the joints)" if wide else "")


def _values_axis(ax, values: Sequence, log: bool) -> None:
    if log:
        ax.set_xscale("log")
    per_joint = any(isinstance(v, tuple) for v in values)     # "a/b" labels are wide
    ax.set_xticks(_positions(values, values), [_text(v) for v in values],
                  rotation=60 if len(values) > 4 else 30 if per_joint else 0, fontsize=6)


def _positions(xs: Sequence, values: Sequence) -> np.ndarray:
    """Where the points ``xs`` sit on the axis of the sorted ``values``: at their value, or at their
    rank when the points are per-joint tuples (no one number orders them)."""
    if any(isinstance(v, tuple) for v in values):
        return np.array([values.index(x) for x in xs], dtype=float)
    return np.array(xs, dtype=float)
    ax.minorticks_off()


def robustness_figures(rows: Sequence[dict], judge=None, upper=None) -> list[Drawn]:
    """The figures of :func:`iter_robustness_figures`, as a list (all open at once)."""
    return list(iter_robustness_figures(rows, judge, upper))


def _failed_fractions(rs: Sequence[dict], judge) -> dict[tuple[str, str], float]:
    """(scenario, controller) -> the fraction of its episodes that ``judge`` fails."""
    n: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    for r in rs:
        k = n[(r["scenario"], r["controller"])]
        k[0] += not judge(r)
        k[1] += 1
    return {k: f / m for k, (f, m) in n.items()}


def iter_robustness_figures(rows: Sequence[dict], judge=None, upper=None) -> Iterator[Drawn]:
    """Each metric against each swept axis, one line per controller with its 95 % band; heat maps.

    One figure per base scenario and axis, a 2 x 4 grid: six metrics, the percentage of failed
    episodes, and the legend. With a second axis, its values are told apart by line style and
    marker. Points where some episodes diverged or failed are marked x; where all did, x sits on the
    top edge of the panel. For two-axis sweeps, :func:`heatmap_figure` follows. Drawn one at a
    time: save (and so close) each before asking for the next.

    ``judge`` (row -> bool, optional): the success criterion; the failed panel then counts the
    episodes that fail it (not only those that did not finish). ``upper`` (metric -> float or
    scenario -> float callable, optional): the largest value a metric can physically take (the torque
    limit for peak torque); the confidence bands are clipped to [0, upper].
    """
    for base, rs, axes, aggs in _sweep(rows):
        judged = _failed_fractions(rs, judge) if judge is not None else None
        ctrls = controllers_in_order(rs)
        colors = controller_colors(ctrls)
        for axis in axes:
            others = [a for a in axes if a != axis]
            combos = sorted({tuple(v[o] for o in others) for _, v in aggs})
            xs = sorted({v[axis] for _, v in aggs})
            # Ratios and noise levels are read on a log scale (0.5 and 2 equally far from 1).
            log_x = (not isinstance(xs[0], tuple) and min(xs) > 0 and len(xs) > 2
                     and max(xs) / min(xs) >= 4)
            with _style() as plt:
                fig, grid = plt.subplots(2, 4, figsize=(TEXT_WIDTH, 4.4))
                for ax, m in zip(grid.flat, _CURVE_METRICS):
                    for c in ctrls:
                        color = colors[c]
                        for k, combo in enumerate(combos):
                            pts = sorted((v[axis], a) for a, v in aggs if a["controller"] == c
                                         and tuple(v[o] for o in others) == combo)
                            if not pts:
                                continue
                            x = _positions([p[0] for p in pts], xs)
                            style = dict(color=color, ls=JOINT_STYLES[k % len(JOINT_STYLES)],
                                         marker=_MARKERS[k % len(_MARKERS)], ms=2.5, lw=1.0,
                                         gid=f"controller:{c}")
                            failed = np.array([_failed(p[1]) if judged is None
                                               else judged[(p[1]["scenario"], c)] for p in pts])
                            if m == FAILED:
                                ax.plot(x, 100 * failed, **style)
                                continue
                            y = np.array([p[1][f"{m}_mean"] for p in pts])
                            ci = np.nan_to_num(np.array([p[1][f"{m}_ci95"] for p in pts]))
                            ax.plot(x, y, **style)
                            if len(combos) == 1:    # several bands per controller would hide the lines
                                # the metrics are >= 0: a t interval of few seeds may reach below
                                top = y + ci
                                if upper is not None and m in upper:     # a physical bound (the torque limit)
                                    top = np.minimum(top, upper[m])
                                ax.fill_between(x, np.maximum(y - ci, 0.0), top, color=color, alpha=0.15, lw=0)
                            some = (failed > 0) & np.isfinite(y)
                            if some.any():
                                ax.plot(x[some], y[some], "x", color=color, ms=6, mew=1.3, gid="failed")
                            every = ~np.isfinite(y)
                            if every.any():     # no mean to draw: on the top edge
                                ax.plot(x[every], np.ones(every.sum()), "x", color=color, ms=6, mew=1.3,
                                        transform=ax.get_xaxis_transform(), clip_on=False, gid="all-failed")
                    if m == FAILED:
                        ax.set_ylim(-5, 105)
                    else:
                        ys = [v for ln in ax.get_lines() if ln.get_gid() != "all-failed"
                              for v in np.asarray(ln.get_ydata(), dtype=float)]
                        if all(v > 0 for v in ys if np.isfinite(v)) and _spread(ys) > _LOG_SPREAD:
                            ax.set_yscale("log")
                    _values_axis(ax, xs, log_x)
                    ax.set_title(metric_label(m, short=True))
                legend_ax = grid.flat[-1]
                legend_ax.axis("off")
                handles = [_proxy(color=colors[c], lw=1.5) for c in ctrls]
                labels = list(ctrls)
                if len(combos) > 1:
                    for k, combo in enumerate(combos):
                        handles.append(_proxy(color="0.3", ls=JOINT_STYLES[k % len(JOINT_STYLES)],
                                              marker=_MARKERS[k % len(_MARKERS)], ms=3))
                        labels.append(", ".join(f"{axis_symbol(o)} = {_text(v)}" for o, v in zip(others, combo)))
                handles.append(_proxy(color="0.3", ls="none", marker="x", ms=6, mew=1.3))
                labels.append("some (or, on the top edge,\nall) episodes failed")
                legend_ax.legend(handles, labels, loc="center", fontsize=7)
                fig.supxlabel(_axis_text(axis, xs), fontsize=8)
            name = f"robustness_{base}_{axis.removeprefix('axis_')}"
            caption = (f"Each metric against {plain(axis_label(axis))}, one line per controller (mean over "
                       "its finished episodes" + ("" if len(combos) > 1 else ", shaded: 95 % confidence band")
                       + "); × where some episodes diverged or failed, × on a panel's top edge where all did"
                       + ("; failed (%): the episodes that fail the success criterion (docs/leaderboard.md)"
                          if judge is not None else "; failed (%): the episodes that did not finish")
                       + (f"; line style and marker: {', '.join(plain(axis_label(o)) for o in others)} (no "
                          "confidence bands: they would hide the lines)" if len(combos) > 1 else "") + ".")
            yield Drawn(name, fig, caption, f"Robustness of `{base}` against {plain(axis_label(axis)).split(' (')[0]}")
        if len(axes) == 2:
            yield heatmap_figure(base, rs, axes, aggs)


def heatmap_figure(base: str, rows: Sequence[dict], axes: Sequence[str], aggs) -> Drawn:
    """Mean RMS tracking error over a two-axis sweep, one panel per controller, one colour scale."""
    ax1, ax2 = axes
    ctrls = controllers_in_order(rows)
    v1 = sorted({v[ax1] for _, v in aggs})
    v2 = sorted({v[ax2] for _, v in aggs})
    Z = {c: np.full((len(v2), len(v1)), np.nan) for c in ctrls}
    for a, v in aggs:
        Z[a["controller"]][v2.index(v[ax2]), v1.index(v[ax1])] = a["rms_error_mean"]
    finite = np.concatenate([z[np.isfinite(z) & (z > 0)] for z in Z.values()] + [np.zeros(0)])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (1e-3, 1.0)
    if hi <= lo:
        lo, hi = lo / 2, hi * 2
    cols = min(len(ctrls), 3)
    nrows = math.ceil(len(ctrls) / cols)
    with _style() as plt:
        fig, grid = plt.subplots(nrows, cols, figsize=(TEXT_WIDTH, 2.1 * nrows + 0.5), squeeze=False)
        from matplotlib.colors import LogNorm

        cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
        norm = LogNorm(lo, hi)
        colors = controller_colors(ctrls)
        im = None
        for k, ax in enumerate(grid.flat):
            if k >= len(ctrls):
                ax.axis("off")
                continue
            c = ctrls[k]
            im = ax.imshow(np.ma.masked_invalid(Z[c]), origin="lower", aspect="auto", cmap=cmap, norm=norm)
            for (iy, ix), val in np.ndenumerate(Z[c]):
                cell = cmap(norm(val)) if np.isfinite(val) else cmap.get_bad()
                ax.text(ix, iy, f"{val:.2g}" if np.isfinite(val) else "failed", ha="center", va="center",
                        fontsize=6, color=ink_on(cell))           # black or white, by the cell's luminance
            ax.set_xticks(range(len(v1)), [_text(v) for v in v1])
            ax.set_yticks(range(len(v2)), [_text(v) for v in v2])
            ax.grid(False)
            ax.set_title(c, color=text_color(colors[c]), fontweight="bold")
            if k % cols == 0:
                ax.set_ylabel(axis_label(ax2))
            if k // cols == nrows - 1 or k + cols >= len(ctrls):
                ax.set_xlabel(axis_label(ax1))
        fig.colorbar(im, ax=grid.ravel().tolist(), label="RMS tracking error (rad)", shrink=0.9)
    caption = (f"Mean RMS tracking error over {plain(axis_label(ax1))} × {plain(axis_label(ax2))}, one "
               "panel per controller on one logarithmic colour scale, the value (rad) in each cell; grey: every "
               "episode failed.")
    return Drawn(f"heatmap_{base}", fig, caption, f"Heat map of `{base}`")


# -- identification (the paper's Figs. 2 and 3) --------------------------------------------------------

#: Colours of the identification figures: the plant's measurement, and the model, which is the
#: stochastic controller's shaping filter (so it has that controller's colour).
PLANT_COLOR = REFERENCE_COLOR


def _spectrum_axes(plt, n: int):
    return plt.subplots(1, n, figsize=(COLUMN_WIDTH if n == 1 else TEXT_WIDTH, 2.6), squeeze=False)[1][0]


def _shown(sp) -> np.ndarray:
    return (sp.f > 0) & (sp.f < 4 * sp.peak_hz)


def spectrum_figure(result, name: str = "fig2_spectrum", what: str = "") -> Drawn:
    """Fig. 2: the power spectrum of the measured theta_i after a hammer blow on link i, per joint."""
    with _style() as plt:
        axes = _spectrum_axes(plt, len(result.spectra))
        fig = axes[0].figure
        n = len(result.spectra)
        for i, (a, sp) in enumerate(zip(axes, result.spectra)):
            sel = _shown(sp)
            a.semilogy(sp.f[sel], sp.psd_hammer[sel], color=PLANT_COLOR, lw=0.7, gid="plant")
            a.axvline(sp.peak_hz, color="C3", ls=":", lw=1, label=f"elastic side-band {sp.peak_hz:.3g} Hz")
            a.axvline(sp.cutoff_hz, color="0.5", ls="--", lw=0.8, label=f"rigid cutoff {sp.cutoff_hz:.2g} Hz")
            a.set_xlabel("frequency $f$ (Hz)")
            a.set_ylabel(f"PSD of ${_joint(THETA, i, n)}$ (rad$^2$/Hz)")
            if n > 1:
                a.set_title(f"joint {i + 1}: hammer on link {i + 1}")
            a.legend(loc="upper right")
    caption = ("Power spectral density of the measured link angle θ after a hammer blow on the link"
               + (f", {what}" if what else "") + "; the elastic side-band (dotted) is sought above the rigid "
               "cutoff (dashed).")
    return Drawn(name, fig, caption)


def _out_of_band_ratio(sp) -> tuple[float, float]:
    """Largest ratio (>= 1) between model and plant PSD outside the fitted band, in the plotted range,
    and its frequency (Hz). The plant's PSD is median-smoothed first so that noise does not count."""
    from scipy.ndimage import median_filter

    sel = _shown(sp)
    f, plant, model = sp.f[sel], median_filter(sp.psd_hammer[sel], size=31, mode="nearest"), sp.psd_model[sel]
    out = (f < sp.band[0]) | (f > sp.band[1])
    ok = out & (plant > 0) & (model > 0)
    if not ok.any():
        return 1.0, float("nan")
    r = np.abs(np.log10(model[ok] / plant[ok]))
    k = int(np.argmax(r))
    return float(10 ** r[k]), float(f[ok][k])


def _compact(x: float) -> str:
    """Three significant digits, a short exponent: ``13100`` -> ``"1.31e4"``."""
    return f"{x:.3g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _round2(x: float) -> str:
    """``2626`` -> ``"2600"``: two significant digits, no exponent."""
    return f"{float(f'{x:.2g}'):g}" if x < 1e6 else f"{x:.1e}"


def model_spectrum_figure(result, name: str = "fig3_model_spectrum", what: str = "") -> Drawn:
    """Fig. 3: the plant's spectrum and that of model (24)-(25) with the fitted shaping filter.

    The model is fitted over the band around the elastic peak only (shaded; solid inside, dashed
    outside). Outside it the model, which has the plant's poles but not its zeros, departs from the
    plant; the largest departure in the plotted range is written on the figure.
    """
    sf = result.shaping
    color = controller_color("stochastic")
    ratios = [_out_of_band_ratio(sp) for sp in result.spectra]
    with _style() as plt:
        axes = _spectrum_axes(plt, len(result.spectra))
        fig = axes[0].figure
        n = len(result.spectra)
        for i, (b, sp) in enumerate(zip(axes, result.spectra)):
            sel = _shown(sp)
            inside = sel & (sp.f >= sp.band[0]) & (sp.f <= sp.band[1])
            b.semilogy(sp.f[sel], sp.psd_hammer[sel], color=PLANT_COLOR, lw=0.7, label="(a) plant", gid="plant")
            b.semilogy(sp.f[inside], sp.psd_model[inside], color=color, lw=1.6, label="(b) model (24)–(25)",
                       gid="model-band")
            b.semilogy(sp.f[sel], sp.psd_model[sel], color=color, lw=1.0, ls="--", gid="model",
                       label="(b) outside the fitted band")
            b.axvspan(*sp.band, color=color, alpha=0.12, lw=0, label="fitted band")
            ratio, at = ratios[i]
            b.set_title(rf"$\omega_N$ = {sf.omega_n[i]:.4g} rad/s, $\zeta$ = {sf.zeta[i]:.3g}, "
                        rf"$q$ = {_compact(sf.q[i])}, $b$ = {_compact(sf.b[i])}"     # the y label names the joint
                        + f"\noutside the band: up to ×{_round2(ratio)} from the plant (at {at:.2g} Hz)",
                        fontsize=7)
            b.set_xlabel("frequency $f$ (Hz)")
            b.set_ylabel(f"PSD of ${_joint(THETA, i, n)}$ (rad$^2$/Hz)")
            b.legend(loc="upper right")
    worst = max(r for r, _ in ratios)
    caption = ("Power spectral density of θ after the hammer blow, (a) measured on the plant and (b) of "
               "the model (24)–(25) with the identified shaping filter" + (f", {what}" if what else "")
               + ". The model is fitted over the shaded band around the elastic peak only (solid there, dashed "
               f"outside); outside it the model, which has the plant's poles but not its zeros, differs from "
               f"the plant by up to ×{_round2(worst)} in the plotted range.")
    return Drawn(name, fig, caption)


def identification_figures(result, out: Path | None = None, prefix: str = "", what: str = ""):
    """Figs. 2 and 3 of an identification result.

    Parameters
    ----------
    result : IdentificationResult
        With its spectra.
    out : Path, optional
        Directory: when given, the figures are saved there (PNG, SVG, PDF) and the PNG paths returned.
    prefix : str
        Prefix of the file stems.

    Returns
    -------
    list of Path (with ``out``) or list of Drawn
    """
    drawn = [spectrum_figure(result, f"{prefix}fig2_spectrum", what),
             model_spectrum_figure(result, f"{prefix}fig3_model_spectrum", what)]
    if out is None:
        return drawn
    return [save(d, out)[0] for d in drawn]


def convergence_figure(values: dict[str, Sequence[float]], trials: int, name: str = "convergence") -> Drawn:
    """The tuner's convergence: the best objective so far against the trial number, one line per
    controller (``flexbench tune``).

    Parameters
    ----------
    values : dict
        ``{controller: objective of trials 0, 1, ...}`` (rad), in the order of the suite.
    trials : int
        The budget per controller (the x axis runs to it).
    name : str
        File stem.
    """
    best = {c: np.minimum.accumulate(np.asarray(v, dtype=float)) for c, v in values.items() if len(v)}
    finite = [float(x) for b in best.values() for x in b if np.isfinite(x) and x > 0]
    log = _spread(finite) > _LOG_SPREAD if finite else False
    many = len(best) > 4          # then the legend goes beside the axes, where it hides no line
    colors = controller_colors(best)
    with _style() as plt:
        fig, ax = plt.subplots(figsize=(TEXT_WIDTH if many else COLUMN_WIDTH, 2.4 if not many else 3.0))
        for c, b in best.items():
            line, = ax.step(np.arange(1, len(b) + 1), b, where="post", color=colors[c], label=c)
            line.set_gid(f"controller:{c}")
        if log:
            ax.set_yscale("log")
        ax.set_xlim(1, max(trials, 2))
        ax.set_xlabel("trials evaluated")
        ax.set_ylabel("best objective so far (rad)")
        ax.set_title(f"{trials} trials per controller")
        if best and many:
            ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize="small", frameon=False)
        elif best:
            ax.legend(loc="upper right")
    caption = (f"Best objective so far against the trial number, {trials} trials per controller (the same "
               "budget for each; lower is better).")
    return Drawn(name, fig, caption)
