"""Controller colours that tell every controller apart (a user's plug-in included), labels that read
(WCAG contrast), and the torque figure's zoom on the controllers that a saturating one hides."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from flexbench.style import (BUILTIN_COLORS, MIN_DISTANCE, PLUGIN_COLORS, contrast, controller_color,
                             controller_colors, delta_e, ink_on, lab, text_color)

#: The plug-in of docs/extending.md and names a user might give.
PLUGINS = ["my_controllers:MyPD", "mypkg.ctrl:Mine", "composite-2enc", "pd-gravity-fast", "lqr", "ppo-policy",
           "team.a:Ctrl", "team.b:Ctrl"]


def test_lab_and_contrast_match_the_standards_values():
    assert lab((1.0, 1.0, 1.0)) == pytest.approx((100.0, 0.0, 0.0), abs=0.05)
    assert lab((0.0, 0.0, 0.0)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert lab((1.0, 0.0, 0.0)) == pytest.approx((53.24, 80.09, 67.20), abs=0.05)    # sRGB red, D65
    assert contrast((0, 0, 0), (1, 1, 1)) == pytest.approx(21.0, abs=0.01)
    assert contrast((0.5, 0.5, 0.5), (1, 1, 1)) == pytest.approx(3.98, abs=0.01)      # #808080 on white
    assert delta_e((1, 0, 0), (1, 0, 0)) == 0.0


def test_no_two_palette_colours_are_near_identical():
    palette = list(BUILTIN_COLORS.values()) + list(PLUGIN_COLORS)
    worst = min(delta_e(a, b) for a, b in itertools.combinations(palette, 2))
    assert worst >= MIN_DISTANCE, worst
    # plug-in colours are lines on white: none lighter than L* = 75
    assert max(lab(c)[0] for c in PLUGIN_COLORS) <= 75.0


def test_a_plugin_gets_a_colour_distinct_from_every_builtin_and_every_other_plugin():
    for name in PLUGINS:
        c = controller_color(name)
        assert min(delta_e(c, b) for b in BUILTIN_COLORS.values()) >= MIN_DISTANCE, name
        assert controller_color(name) == c                   # stable
    together = controller_colors(list(BUILTIN_COLORS) + PLUGINS)
    worst = min(delta_e(together[a], together[b]) for a, b in itertools.combinations(together, 2))
    assert worst >= MIN_DISTANCE
    assert controller_colors(PLUGINS[::-1]) == controller_colors(PLUGINS)      # not the order's
    # two names whose hashes meet: the second moves, the first keeps its own colour
    seen: dict[int, str] = {}
    for i in range(100):
        k = PLUGIN_COLORS.index(controller_color(f"c{i}"))
        if k in seen:
            pair = (seen[k], f"c{i}")
            break
        seen[k] = f"c{i}"
    both = controller_colors(pair)
    assert controller_color(pair[0]) == controller_color(pair[1]) and both[pair[0]] != both[pair[1]]
    assert both[min(pair)] == controller_color(min(pair))


def test_label_colours_read_on_white_and_cell_text_on_its_cell():
    import matplotlib

    for c in list(BUILTIN_COLORS.values()) + list(PLUGIN_COLORS):
        t = text_color(c)
        assert contrast(t, (1, 1, 1)) >= 4.5
        if contrast(c, (1, 1, 1)) >= 4.5:
            assert t == pytest.approx(c)                      # readable colours are left as they are
    # the inverse-dynamics-pd orange (and a yellow) would not read as text on white
    assert contrast(BUILTIN_COLORS["inverse-dynamics-pd"], (1, 1, 1)) < 3
    viridis = matplotlib.colormaps["viridis"]
    for v in np.linspace(0, 1, 256):
        cell = viridis(v)
        ink = (0, 0, 0) if ink_on(cell) == "k" else (1, 1, 1)
        assert contrast(ink, cell[:3]) >= 4.5, v


def test_heat_map_cell_labels_contrast_with_their_cells():
    from matplotlib.colors import to_rgb
    from test_report import sweep_rows

    from flexbench.report.figures import robustness_figures

    drawn = robustness_figures(sweep_rows())
    heat = next(d for d in drawn if d.name.startswith("heatmap"))
    checked = 0
    for ax in heat.figure.axes:
        ims = ax.get_images()
        if not ims:
            continue
        rgba = ims[0].to_rgba(ims[0].get_array())            # the cells' colours (grey where masked)
        for t in ax.texts:
            x, y = t.get_position()
            cell = rgba[int(round(y)), int(round(x))][:3]
            assert contrast(to_rgb(t.get_color()), cell) >= 4.5, (t.get_text(), cell)
            checked += 1
        assert contrast(to_rgb(ax.title.get_color()), (1, 1, 1)) >= 4.5
    assert checked == 12
    import matplotlib.pyplot as plt

    for d in drawn:
        plt.close(d.figure)


def _episode(name: str, tau_scale: float, n: int = 400):
    from flexbench.episode import Episode

    t = np.arange(n) * 1e-3
    tau = (tau_scale * np.sin(20 * t))[:, None]
    z = np.zeros((n, 1))
    # theta = theta_d = 0, phi = tau / 100: the deflection follows the torque
    return Episode("nominal", name, 0, "ok", "", t[-1], {"rms_error": 0.0}, t, z, z, tau / 100, z, z, tau, tau,
                   tau, np.zeros((n, 1)), ["theta1"], {}, np.zeros(n, dtype=np.int64), np.zeros((n, 2)), 1e-3, 0.2)


def test_torque_figure_zooms_on_the_controllers_a_saturating_one_hides():
    import matplotlib.pyplot as plt

    from flexbench.report.figures import torque_figure, zoomed

    eps = [_episode("slow", 50.0), _episode("composite", 2.0), _episode("mypkg.ctrl:Mine", 3.0)]
    assert [e.controller for e in zoomed(eps, lambda e: e.tau)] == ["composite", "mypkg.ctrl:Mine"]
    fig = torque_figure(eps, "q", np.array([50.0])).figure
    zoom = next(ax for ax in fig.axes if ax.get_gid() == "zoom:tau")
    names = [ln.get_gid() for ln in zoom.get_lines() if (ln.get_gid() or "").startswith("controller:")]
    assert names == ["controller:composite", "controller:mypkg.ctrl:Mine"]
    lo, hi = zoom.get_ylim()
    assert 3.0 <= hi < 4.0 and -4.0 < lo <= -3.0               # the small ones' scale, not the limit's
    assert fig.axes[1].get_ylabel() == r"$\phi - \theta$ (rad)"   # the full-scale panels come first
    assert "zoom" in torque_figure(eps, "q", None).caption
    plt.close("all")
    same = [_episode("slow", 5.0), _episode("composite", 2.0)]
    fig = torque_figure(same, "q", np.array([50.0])).figure
    assert not [ax for ax in fig.axes if (ax.get_gid() or "").startswith("zoom")]     # nothing hidden: no zoom
    assert not zoomed([dataclasses.replace(same[0])], lambda e: e.tau)
    plt.close("all")
