"""Reports and scenario recordings: from results files alone, with fixed criteria.

The figures are checked by reading them back: every figure report.md links exists as PNG, SVG and
PDF with a caption; each controller's line has its colour from flexbench.style (in the Line2D and in
the SVG); Figs. 2-3 come back identical from the stored spectra; a figure that cannot be drawn is
stated in report.md with the reason.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
import sys

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgb
from rerun.chunk import RrdReader

from flexbench.arm import load_arm
from flexbench.cli import main
from flexbench.estimation.shaping import ShapingFilter
from flexbench.harness import runtime_for
from flexbench.report import (CRITERIA, aggregate, identification_figures, paper_claims, paper_sweep_table,
                              robustness_figures, save, torque_figure, tracking_figure)
from flexbench.report.figures import FORMATS
from flexbench.report.identification import SHAPING_UNITS, SpectraError, load_spectra
from flexbench.report.labels import eigenvalues_from_json, format_eigenvalues
from flexbench.results import iter_series, load_series
from flexbench.runner import run_suite, write_scenario_recording
from flexbench.loading import load_suite
from flexbench.style import REFERENCE_COLOR, controller_color, hex_color, text_color

METRICS = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "rms_torque", "peak_torque",
           "rms_deflection", "compute_us_mean", "compute_us_p99", "realtime_margin")


def row(scenario, controller, seed_index=0, status="ok", **metrics):
    r = {"scenario": scenario, "controller": controller, "seed": 100 + seed_index, "seed_index": seed_index,
         "status": status, "message": "" if status == "ok" else "diverged at t = 1 s"}
    r.update({m: float("nan") if status != "ok" else 0.01 for m in METRICS})
    r.update(metrics)
    return r


def test_aggregate_mean_std_and_confidence_interval():
    rows = [row("s", "c", k, rms_error=v) for k, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    rows.append(row("s", "c", 4, status="diverged"))
    a = aggregate(rows)[0]
    assert a["n"] == 5 and a["n_ok"] == 4 and a["frac_diverged"] == pytest.approx(0.2)
    assert a["rms_error_mean"] == pytest.approx(2.5)
    assert a["rms_error_std"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    # Student t with 3 degrees of freedom: 3.182
    assert a["rms_error_ci95"] == pytest.approx(3.1824 * a["rms_error_std"] / 2, rel=1e-3)


META = {"scenarios": [{"name": "nominal", "reference": {"d": 1.0}}, {"name": "mismatch", "reference": {"d": 1.0}}]}


def test_paper_claims_follow_the_criteria():
    d = 1.0
    rows = [row("nominal", "slow", max_error=0.76), row("nominal", "composite", max_error=0.003),
            row("nominal", "stochastic", max_error=0.005), row("mismatch", "composite", rms_error=0.002),
            row("mismatch", "stochastic", rms_error=0.013)]
    analysis = {"eigenvalues": {"mismatch": {
        "stochastic": {"method": "jacobian", "eigenvalues": [[0.41, 14.0], [0.41, -14.0], [-3.0, 0.0]]},
        "composite": {"method": "skipped", "eigenvalues": [], "reason": "cannot be deep-copied"}}}}
    claims = paper_claims(rows, [], META, analysis)
    assert [c.verdict for c in claims] == ["reproduced", "partly reproduced", "not reproduced"]
    assert "stochastic +0.41 ± 14j" in claims[2].evidence          # the mechanism is quoted, formatted
    assert "composite not linearised (cannot be deep-copied)" in claims[2].evidence
    # analysis.json of runs from before it stored numbers: strings, quoted as they are
    legacy = paper_claims(rows, [], META, {"eigenvalues": {"mismatch": {"stochastic": ["+0.41 ± 14j"]}}})
    assert "stochastic +0.41 ± 14j" in legacy[2].evidence
    # at the threshold of "fails to follow" the claim flips
    rows[0]["max_error"] = CRITERIA["fails_to_follow"] * d * 0.99
    assert paper_claims(rows, [], META)[0].verdict == "not reproduced"
    rows[0].update(status="diverged", max_error=float("nan"))
    assert paper_claims(rows, [], META)[0].verdict == "reproduced"
    rows[4]["rms_error"] = 0.001
    assert paper_claims(rows, [], META)[2].verdict == "reproduced"


def test_paper_sweep_table_counts_seeds():
    rows = []
    for eps in (0.01, 0.02):
        for k in range(2):
            for ratio in (1.0, 0.75):
                for c, rms, mx in (("slow", 0.3, 0.8), ("composite", 0.002, 0.005), ("stochastic", 0.003, 0.006)):
                    bad = eps == 0.02 and c == "stochastic"
                    r = row(f"eps[eps={eps},eps_ratio={ratio}]", c, k, rms_error=0.05 if bad else rms,
                            max_error=0.08 if bad else mx)
                    r.update(axis_plant_eps=eps, axis_eps_ratio=ratio)
                    rows.append(r)
    table = paper_sweep_table(rows, {"scenarios": [{"reference": {"d": 1.0}}]})
    lines = table.splitlines()
    assert lines[2] == "| 0.01 | 2/2 | 2/2 | 0/2 |"
    assert lines[3] == "| 0.02 | 2/2 | 0/2 | 0/2 |"


def sweep_rows():
    """Two axes, two controllers, three seeds; controller `b` fails every episode at eps_ratio 2."""
    rows = []
    for ratio in (0.5, 1.0, 2.0):
        for noise in (1e-4, 1e-3):
            for c in ("stochastic", "b"):
                for k in range(3):
                    failed = c == "b" and ratio == 2.0
                    r = row(f"x[eps_ratio={ratio},noise_std={noise}]", c, k, status="diverged" if failed else "ok",
                            **({} if failed else {"rms_error": ratio * noise * (k + 1)}))
                    r.update(axis_eps_ratio=ratio, axis_measurement_noise_std=noise)
                    rows.append(r)
    return rows


def controller_lines(fig):
    """``(name, Line2D)`` of every controller's line in a figure (gid ``controller:<name>[:end]``)."""
    return [(ln.get_gid().split(":")[1], ln) for ax in fig.axes for ln in ax.get_lines()
            if (ln.get_gid() or "").startswith("controller:")]


def assert_controller_colours(fig) -> None:
    lines = controller_lines(fig)
    assert lines
    for name, ln in lines:
        assert to_rgb(ln.get_color()) == pytest.approx(controller_color(name), abs=1e-9), name


def svg_colours(path) -> dict[str, set[str]]:
    """Stroke colours of the controllers' lines in an SVG written by flexbench.report.figures.save."""
    out: dict[str, set[str]] = {}
    for name, colour in re.findall(r'<g id="controller:([^":]+)">\s*<path[^>]*?stroke: (#[0-9a-f]{6})',
                                   path.read_text()):
        out.setdefault(name, set()).add(colour)
    return out


def test_robustness_figures_one_and_two_axes(tmp_path):
    drawn = robustness_figures(sweep_rows())
    assert sorted(d.name for d in drawn) == ["heatmap_x", "robustness_x_eps_ratio",
                                             "robustness_x_measurement_noise_std"]
    curves = next(d for d in drawn if d.name == "robustness_x_eps_ratio")
    assert_controller_colours(curves.figure)
    titles = [ax.get_title() for ax in curves.figure.axes]
    assert r"RMS $\|e\|$ (rad)" in titles and "failed (%)" in titles and r"peak $|\tau_i|$ (N m)" in titles
    assert not any("rms_error" in t or "axis_" in t for t in titles)      # human names with units
    assert curves.figure.get_supxlabel() == r"assumed / true $\varepsilon$"
    # b failed every episode at eps_ratio 2: no mean, so an x on the panel's top edge (axes y = 1)
    marks = [ln for ax in curves.figure.axes for ln in ax.get_lines() if ln.get_gid() == "all-failed"]
    assert marks and all(list(ln.get_xdata()) == [2.0] and list(ln.get_ydata()) == [1.0] for ln in marks)
    heat = next(d for d in drawn if d.name == "heatmap_x")
    assert "failed" not in [t.get_text() for t in heat.figure.axes[0].texts]
    assert "failed" in [t.get_text() for t in heat.figure.axes[1].texts]
    # the title in the controller's colour, darkened where it would not read on white (WCAG 4.5)
    assert to_rgb(heat.figure.axes[0].title.get_color()) == pytest.approx(text_color(controller_color("stochastic")))
    paths = save(curves, tmp_path)
    for d in drawn:
        plt.close(d.figure)
    assert [p.suffix for p in paths] == [".png", ".svg", ".pdf"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert svg_colours(tmp_path / "robustness_x_eps_ratio.svg") == {
        c: {hex_color(controller_color(c))} for c in ("stochastic", "b")}


def test_robustness_figures_take_a_value_per_joint():
    """A sweep point with one value per joint (a list, as in a results row read back from JSON) is
    drawn at its rank and labelled with every joint's value."""
    rows = []
    for points in ([0.5, 0.25], [1.0, 0.5], [2.0, 1.0]):
        for k in range(2):
            r = row(f"y[backlash={points}]", "pd-gravity", k, rms_error=points[0] * (k + 1))
            r["axis_backlash"] = list(points)
            rows.append(r)
    drawn = robustness_figures(rows)
    curves = next(d for d in drawn if d.name == "robustness_y_backlash")
    (_, line), *_ = controller_lines(curves.figure)
    assert list(line.get_xdata()) == [0.0, 1.0, 2.0]
    ticks = [t.get_text() for t in curves.figure.axes[0].get_xticklabels()]
    assert ticks == ["0.5/0.25", "1/0.5", "2/1"]
    for d in drawn:
        plt.close(d.figure)


def test_the_report_package_does_not_import_matplotlib():
    code = ("import sys, flexbench.report, flexbench.compare, flexbench.cli; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


# -- a run of the paper report, small --------------------------------------------------------------

PAPER = """
name = "mini-paper"
seeds = 1
report = "paper"
controllers = ["slow", "stochastic", "pd-gravity"]
[defaults]
duration = 1.0
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { t_m = 0.8 }
identification = { duration = 10.0 }
[params.slow]
lp = 16.0
lv = 8.0
[params.stochastic]
lp = 16.0
lv = 8.0
q_xi = 0.0
q_xi_dot = 0.1
r = 1.0
[[scenario]]
name = "nominal"
"""


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """A paper-report run: identification, eigenvalues (Jacobian and ERA), Figs. 2-4, no composite."""
    d = tmp_path_factory.mktemp("paper")
    (d / "mini.toml").write_text(PAPER)
    suite = load_suite(str(d / "mini.toml"))
    run_suite(suite, d / "run", jobs=1, executor="serial", record=False)
    return suite, d / "run"


def linked(report_md: str) -> list[tuple[str, str]]:
    """``(label, stem)`` of every figure linked in report.md."""
    return re.findall(r"!\[([^\]]+)\]\(figures/([^)]+)\.png\)", report_md)


def test_every_linked_figure_exists_in_three_formats_with_a_caption(paper_run):
    _, out = paper_run
    text = (out / "report.md").read_text()
    figs = linked(text)
    assert {stem for _, stem in figs} == {"fig2_spectrum", "fig3_model_spectrum", "fig4_slow", "tracking_nominal",
                                          "torque_nominal"}
    magic = {"png": b"\x89PNG", "svg": b"<?xml", "pdf": b"%PDF"}
    for label, stem in figs:
        for ext in FORMATS:
            assert (out / "figures" / f"{stem}.{ext}").read_bytes()[:5].startswith(magic[ext]), (stem, ext)
        # the caption line comes right after the link, with links to the vector files
        after = text[text.index(f"](figures/{stem}.png)"):].split("\n")[2]
        assert after.startswith(f"*{label}.* ") and f"figures/{stem}.svg" in after and f"figures/{stem}.pdf" in after
    assert "Fig. 3.* " in text and "differs from the plant by up to ×" in text   # the out-of-band note


def test_figures_that_cannot_be_drawn_are_stated(paper_run):
    _, out = paper_run
    text = (out / "report.md").read_text()
    assert "*Fig. 5: not drawn — no stored series of `composite` in scenario `nominal`.*" in text
    assert "*Fig. 6: not drawn — no stored series of `composite`, `stochastic` in scenario `mismatch`.*" in text


def test_report_redraws_figs_2_and_3_from_the_stored_spectra(paper_run, tmp_path):
    suite, out = paper_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "figures")
    assert main(["report", str(copy)]) == 0
    for stem in ("fig2_spectrum", "fig3_model_spectrum"):
        for ext in ("png", "svg"):
            assert (copy / "figures" / f"{stem}.{ext}").read_bytes() == (out / "figures" / f"{stem}.{ext}").read_bytes()
    assert (copy / "report.md").read_text() == (out / "report.md").read_text().replace(str(out), str(copy))
    # the stored spectra are the live identification's, and the figure draws exactly them
    live = runtime_for(suite.scenarios[0]).identification()
    stored = load_spectra(copy / "identification" / "nominal.npz")
    assert stored.shaping == live.shaping
    sp_live, sp = live.spectra[0], stored.spectra[0]
    for field in ("f", "psd_hammer", "psd_model", "frf_motor", "frf_model"):
        np.testing.assert_array_equal(getattr(sp, field), getattr(sp_live, field))
    assert (sp.band, sp.peak_hz, sp.cutoff_hz) == (sp_live.band, sp_live.peak_hz, sp_live.cutoff_hz)
    fig3 = identification_figures(stored)[1].figure
    shown = (sp_live.f > 0) & (sp_live.f < 4 * sp_live.peak_hz)
    by_gid = {ln.get_gid(): ln for ln in fig3.axes[0].get_lines()}
    np.testing.assert_array_equal(by_gid["plant"].get_ydata(), sp_live.psd_hammer[shown])
    np.testing.assert_array_equal(by_gid["model"].get_ydata(), sp_live.psd_model[shown])
    plt.close("all")


def test_a_missing_spectra_file_is_stated(paper_run, tmp_path):
    _, out = paper_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("figures"))
    (copy / "identification" / "nominal.npz").unlink()
    assert main(["report", str(copy)]) == 0
    text = (copy / "report.md").read_text()
    for label in ("Fig. 2", "Fig. 3"):
        assert f"*{label}: not drawn — `identification/nominal.npz` is missing.*" in text
    assert "fig2_spectrum" not in text and not (copy / "figures" / "fig2_spectrum.png").exists()
    assert "figures/fig4_slow.png" in text                   # the rest of the report stands


def test_unreadable_or_foreign_spectra_files_are_refused(paper_run, tmp_path):
    _, out = paper_run
    bad = tmp_path / "identification" / "nominal.npz"
    bad.parent.mkdir()
    bad.write_bytes(b"not a zip file")
    with pytest.raises(SpectraError, match="`identification/nominal.npz` is unreadable"):
        load_spectra(bad)
    good = out / "identification" / "nominal.npz"
    assert load_spectra(good, scenario_hash=json.loads((out / "results.json").read_text())["rows"][0]["scenario_hash"])
    with pytest.raises(SpectraError, match="from another run"):
        load_spectra(good, scenario_hash="0123456789abcdef")


def test_the_analysis_is_the_same_on_the_workers_as_in_this_process(paper_run, tmp_path):
    # The eigenvalues run on the executor's workers (in parallel with each other) when there are any,
    # here in the serial fixture: the same bytes (the ERA's SVD pinned to one BLAS thread in both).
    suite, serial = paper_run
    calls = []
    run_suite(suite, tmp_path / "jobs2", jobs=2, record=False,
              progress=lambda done, total, failures, running=(0, 0.0): calls.append((done, total, running[0])))
    assert (tmp_path / "jobs2" / "analysis.json").read_bytes() == (serial / "analysis.json").read_bytes()
    # they run after the episodes on the same workers: the progress shows the last episode once, and
    # never counts an analysis as a running episode
    assert sum(done == total for done, total, _ in calls) == 1 and calls[-1][0] == calls[-1][1]
    assert all(n <= total - done for done, total, n in calls)


def test_analysis_json_stores_numbers_with_units(paper_run):
    _, out = paper_run
    data = json.loads((out / "analysis.json").read_text())
    assert data["units"] == {"eigenvalues": "1/s"}
    modes = data["eigenvalues"]["nominal"]
    assert list(modes) == ["slow", "stochastic", "pd-gravity"]          # every controller of the suite
    assert modes["slow"]["method"] == modes["stochastic"]["method"] == "jacobian"
    assert modes["pd-gravity"]["method"] == "era" and modes["pd-gravity"]["order"] == 5
    text = (out / "report.md").read_text()
    for name, entry in modes.items():
        pairs = entry["eigenvalues"]
        assert pairs and all(len(p) == 2 and all(isinstance(x, float) for x in p) for p in pairs)
        lam = eigenvalues_from_json(pairs)
        assert np.all(np.diff(lam.real) <= 1e-9)                         # largest real part first
        assert f"| {name} | " in text and ", ".join(format_eigenvalues(lam, 3)) in text   # the report formats
    assert modes["slow"]["eigenvalues"][0][0] > 0                        # claim 1's mechanism
    assert data["identification"] == {"scenario": "nominal", "shaping": "identification/nominal.json",
                                      "spectra": "identification/nominal.npz"}


def test_identification_records_carry_units(paper_run):
    _, out = paper_run
    record = json.loads((out / "identification" / "nominal.json").read_text())
    assert record["_meta"]["units"] == SHAPING_UNITS and record["_meta"]["scenario"] == "nominal"
    shaping = ShapingFilter.from_json(out / "identification" / "nominal.json")    # _meta is ignored
    assert shaping == load_spectra(out / "identification" / "nominal.npz").shaping


def test_figures_draw_controllers_in_suite_order_with_their_colours(paper_run, tmp_path):
    suite, out = paper_run
    order = [c.name for c in suite.controllers]
    episodes = sorted((load_series(p) for p in iter_series(out)), key=lambda e: order.index(e.controller))
    track = tracking_figure(episodes, "t")
    assert_controller_colours(track.figure)
    top, err = track.figure.axes[:2]
    gids = [ln.get_gid() for ln in top.get_lines() if ln.get_gid()]
    assert gids == ["reference"] + [f"controller:{c}" for c in order]
    ref = top.get_lines()[0]
    assert to_rgb(ref.get_color()) == pytest.approx(REFERENCE_COLOR) and ref.get_linestyle() == "--"
    # errors within 30x of each other: one signed linear axis; orders of magnitude apart: log |e|
    assert err.get_yscale() == "linear" and max(e.metrics["max_error"] for e in episodes) < 30 * min(
        e.metrics["max_error"] for e in episodes)
    tiny = dataclasses.replace(episodes[0], controller="composite",
                               theta=episodes[0].theta_d + (episodes[0].theta - episodes[0].theta_d) / 1000)
    mixed = tracking_figure([episodes[0], tiny], "mixed").figure
    assert mixed.axes[1].get_yscale() == "log" and mixed.axes[1].get_ylabel() == "$|e|$ (rad)"
    labels = [t.get_text() for t in track.figure.legends[0].get_texts()]
    assert sorted(labels) == sorted([r"desired $\theta_d$"] + order)
    limit = float(load_arm("single_link").torque_limit[0])
    torque = torque_figure(episodes, "q", np.array([limit]))
    assert_controller_colours(torque.figure)
    lims = sorted(float(ln.get_ydata()[0]) for ln in torque.figure.axes[0].get_lines()
                  if ln.get_gid() == "torque-limit")
    assert lims == [-limit, limit]
    assert torque.figure.axes[1].get_ylabel() == r"$\phi - \theta$ (rad)"
    save(track, tmp_path)
    assert svg_colours(tmp_path / "t.svg") == {c: {hex_color(controller_color(c))} for c in order}
    plt.close("all")


SUITE = """
name = "tiny"
seeds = 3
controllers = ["rigid", "pd-gravity"]
[defaults]
duration = 0.4
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { t_m = 0.3 }
[[scenario]]
name = "a"
[[scenario]]
name = "b"
plant = { eps = 0.02 }
"""


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    (d / "tiny.toml").write_text(SUITE)
    suite = load_suite(str(d / "tiny.toml"))
    run_suite(suite, d / "one", jobs=1, executor="serial")
    run_suite(load_suite(str(d / "tiny.toml"), seed=7), d / "two", jobs=1, executor="serial")
    return d


def test_compare_cli(run_dirs, capsys):
    assert main(["compare", str(run_dirs / "one"), str(run_dirs / "two")]) == 0
    out = capsys.readouterr().out
    assert "rms_error" in out and "beyond the confidence intervals" in out
    assert main(["compare", str(run_dirs / "one"), str(run_dirs)]) == 2     # not a run directory


def test_view_one_scenario_writes_a_recording_of_it(run_dirs, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write_scenario_recording(run_dirs / "one", "b")
    assert path.name == "tiny.b.rrd"
    reader = RrdReader(str(path))
    entities = {c.entity_path for c in reader.stream().to_chunks()}
    assert any(e.startswith("/b/rigid/") for e in entities)
    assert not any(e.startswith("/a/") for e in entities)
    assert main(["view", str(run_dirs / "one"), "--scenario", "a"]) == 0
    assert "no display" in capsys.readouterr().out
    assert main(["view", str(run_dirs / "one"), "--scenario", "nope"]) == 2
    assert "nope" in capsys.readouterr().err


def test_the_report_calls_meanwhile_once_after_its_last_figure_is_handed_over(run_dirs, monkeypatch):
    import flexbench.report.saving as saving
    from flexbench.report import write_report

    events: list[str] = []
    submit = saving.Saver.submit
    monkeypatch.setattr(saving.Saver, "submit", lambda self, d: (events.append("figure"), submit(self, d))[1])
    # the run's recording is written meanwhile: the workers save the figures of the last drawn
    write_report(run_dirs / "one", jobs=2, meanwhile=lambda: events.append("meanwhile"))
    assert events.count("meanwhile") == 1 and events[-1] == "meanwhile" and events.count("figure") >= 2
    assert (run_dirs / "one" / "report.md").is_file()
    # a failure of it is raised once report.md is written, as when it ran after the report
    (run_dirs / "one" / "report.md").unlink()

    def fails():
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_report(run_dirs / "one", jobs=2, meanwhile=fails)
    assert (run_dirs / "one" / "report.md").is_file()


def test_report_regenerates_without_rerunning(run_dirs):
    d = run_dirs / "one"
    before = json.loads((d / "results.json").read_text())
    (d / "report.md").unlink()
    assert main(["report", str(d)]) == 0
    text = (d / "report.md").read_text()
    assert "## Scenario `a`" in text and "rigid" in text
    assert json.loads((d / "results.json").read_text()) == before     # results untouched


def test_bad_identification_file_is_a_load_error(tmp_path, capsys):
    (tmp_path / "identify.json").write_text(json.dumps({"omega_n": [-1.0], "zeta": [0.1], "q": [1.0], "b": [2.0]}))
    (tmp_path / "s.toml").write_text('name = "bad"\ncontrollers = ["stochastic"]\n[params.stochastic]\n'
                                     'shaping = "identify.json"\n[[scenario]]\nname = "a"\n')
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "identify.json" in err and "omega_n" in err
    assert not (tmp_path / "out").exists()
    (tmp_path / "identify.json").write_text('{"omega_n": [10.0], "zeta": [0.1], "q": [1.0]}')
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out")]) == 2
    assert "missing key 'b'" in capsys.readouterr().err
