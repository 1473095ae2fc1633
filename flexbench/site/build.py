"""The site's pages, from :mod:`flexbench.site.sources`: ``index.html`` (the leaderboards and the runs'
tables), ``controllers.html`` and ``controller/<name>.html`` (parameters and where they came from, the
datasheet, per-family results, figures), ``scenarios.html`` and ``scenario/<name>.html`` (the
scenario's definition and every controller's results on it). Figures are copied beside the pages
(``figures/<source>/``, PNG shown, SVG and PDF linked); every link is relative, nothing is fetched.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
from pathlib import Path

from ..controllers.base import resolve_controller, search_space
from ..errors import FlexbenchError
from ..metrics import METRICS
from ..report.labels import metric_label, plain
from ..results import atomic_write_text
from ..scores import NOMINAL_METRICS
from ..style import controller_color, controller_colors, hex_color
from .html import esc, interval_cell, link, num_cell, page, table
from .sources import BOOTSTRAP, DatasheetSource, RunSource, wilson

__all__ = ["build_site", "slug"]

_AGG_METRICS = ("rms_error", "max_error_after_motion", "residual_oscillation", "peak_torque")


def slug(name: str) -> str:
    """A file name for ``name`` (letters, digits, ``-``, ``_`` and ``.`` kept, the rest ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


def _td(text: str, cls: str = "t") -> str:
    return f'<td class="{cls}">{text}</td>'


def _float(x: str) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


class _Site:
    def __init__(self, runs: list[RunSource], sheets: list[DatasheetSource], out: Path) -> None:
        self.runs, self.sheets, self.out = runs, sheets, out
        self.written: list[Path] = []
        self.fig: dict[Path, str] = {}      # source png -> path inside the site
        self.controllers: list[str] = []
        self.scenarios: dict[str, tuple[RunSource, dict]] = {}
        for r in runs:
            for c in r.meta.get("controllers", []):
                name = c.get("name") if isinstance(c, dict) else c
                if name not in self.controllers:
                    self.controllers.append(name)
            for s in r.meta.get("scenarios", []):
                self.scenarios.setdefault(s["name"], (r, s))
        for d in sheets:
            for row in d.rows:
                if row["controller"] not in self.controllers:
                    self.controllers.append(row["controller"])
        # the figures' colours: two plug-ins whose hashed colours meet get distinct ones
        self.colors = controller_colors(self.controllers)

    def ctrl_link(self, c: str, root: str) -> str:
        """A controller's colour swatch and the link to its page."""
        color = self.colors.get(c) or controller_color(c)
        return (f'<span class="sw" style="background:{hex_color(color)}"></span>'
                + link(f"{root}controller/{slug(c)}.html", c))

    def write(self, rel: str, text: str) -> None:
        p = self.out / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, text)
        self.written.append(p)

    def copy_figures(self) -> None:
        used: set[str] = set()
        for src in [*self.runs, *self.sheets]:
            base = slug(src.path.resolve().name)
            while base in used:
                base += "_"
            used.add(base)
            for png in src.figures:
                for ext in ("png", "svg", "pdf"):
                    f = png.with_suffix(f".{ext}")
                    if f.is_file():
                        dst = self.out / "figures" / base / f.name
                        dst.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copyfile(f, dst)
                        self.written.append(dst)
                self.fig[png] = f"figures/{base}/{png.name}"

    def figure(self, png: Path, root: str) -> str:
        rel = self.fig[png]
        alt = png.stem.replace("_", " ")
        others = " ".join(link(f"{root}{rel[:-4]}.{e}", e.upper()) for e in ("svg", "pdf")
                          if png.with_suffix(f".{e}").is_file())
        return f'<figure><img src="{esc(root + rel)}" alt="{esc(alt)}"><figcaption>{esc(alt)} ({others})</figcaption></figure>'

    # -- pages -------------------------------------------------------------------------------------

    def leaderboard(self, r: RunSource, root: str, only: str | None = None) -> str:
        st = r.standings
        head = ["rank", "controller", "robustness", "performance"] + [f"family {f}" for f in st.families] + \
               ["nominal success"] + [plain(metric_label(m, short=True)) for m in NOMINAL_METRICS]
        rows = []
        for s in st.table:
            if only is not None and s.controller != only:
                continue
            cells = [num_cell(s.rank, "d"), _td(self.ctrl_link(s.controller, root)),
                     interval_cell(s.robustness, *st.robustness_ci[s.controller]),
                     interval_cell(s.performance, *st.performance_ci[s.controller])]
            for f in st.families:
                k, n = s.families.get(f, (0, 0))
                cells.append(interval_cell(s.family_rate(f), *wilson(k, n), ".2f") if n else num_cell(math.nan))
            k, n = s.nominal_success
            cells.append(num_cell(k / n if n else math.nan, ".2f"))
            cells += [num_cell(s.nominal[m]) for m in NOMINAL_METRICS]
            rows.append(cells)
        return table(head, rows, "leaderboard")

    def aggregates(self, r: RunSource, root: str, scenario: str | None = None, controller: str | None = None) -> str:
        head = ["scenario", "controller", "finished"] + [plain(metric_label(m, short=True)) for m in _AGG_METRICS]
        rows = []
        for a in r.aggregates:
            if (scenario and a["scenario"] != scenario) or (controller and a["controller"] != controller):
                continue
            rows.append([_td(link(f"{root}scenario/{slug(a['scenario'])}.html", a["scenario"])),
                         _td(self.ctrl_link(a["controller"], root)), num_cell(a["n_ok"] / a["n"], ".2f")]
                        + [num_cell(a[f"{m}_mean"], ".3g", a[f"{m}_ci95"]) for m in _AGG_METRICS])
        return table(head, rows, "results")

    def index(self) -> None:
        body = []
        for r in self.runs:
            body.append(f"<h2>Run {esc(r.name)}</h2><p class=note>From <code>{esc(r.path)}</code>: "
                        f"{len(r.rows)} episodes, {esc(r.meta.get('seeds', '?'))} seed(s) per scenario and "
                        f"controller; flexbench {esc(r.meta.get('flexbench_version', '?'))}"
                        + (f", commit {esc(r.meta['git_commit'])}" if r.meta.get("git_commit") else "") + ".</p>")
            if r.standings is not None:
                how = ("the board's bootstrap intervals, seeds and sweep points resampled, from this "
                       "directory's leaderboard.csv" if r.standings.source == BOOTSTRAP else
                       "normal approximation over the families' rates, Student t over the nominal episodes; this "
                       "directory has no leaderboard.csv of these results, which `flexbench leaderboard DIR` writes")
                body.append("<p class=note>Robustness and performance (docs/leaderboard.md) with their 95 % "
                            f"intervals: {esc(how)}. Family columns: success rate [Wilson 95 % interval]. Click a "
                            "header to sort.</p>")
                body.append(self.leaderboard(r, ""))
                body += [self.figure(p, "") for p in r.figures if p.stem.startswith("leaderboard")]
            else:
                body.append("<p class=note>Means over the finished episodes ± the 95 % half-width over the seeds "
                            f"(units: {esc(', '.join(f'{m} {METRICS[m]}' for m in _AGG_METRICS))}).</p>")
                body.append(self.aggregates(r, ""))
        for d in self.sheets:
            body.append(f"<h2>Datasheet <code>{esc(d.path)}</code></h2>" + self.datasheet_table(d, ""))
        self.write("index.html", page("flexbench results", "".join(body)))

    def datasheet_table(self, d: DatasheetSource, root: str, controller: str | None = None) -> str:
        cols = [("gain_margin_db", "GM (dB)", ".2f"), ("phase_margin_deg", "PM (deg)", ".1f"),
                ("delay_margin_s", "DM (s)", ".4f"), ("peak_sensitivity", "Ms", ".2f"),
                ("bandwidth_hz", "bandwidth (Hz)", ".3g")]
        rows = []
        for row in d.rows:
            if controller and row["controller"] != controller:
                continue
            rows.append([_td(self.ctrl_link(row["controller"], root)), _td(esc(row.get("scenario", ""))),
                         _td(esc(row["pose"])), _td(esc(row.get("status", "")))]
                        + [num_cell(_float(row.get(k)), f) for k, _, f in cols] + [_td(esc(row.get("modes", "")))])
        return table(["controller", "scenario", "pose", "status"] + [h for _, h, _ in cols] + ["modes (f/ζ)"], rows,
                     "datasheet")

    def parameters(self, name: str) -> str:
        rows = []
        for r in self.runs:
            spec = next((c for c in r.meta.get("controllers", []) if isinstance(c, dict) and c.get("name") == name),
                        None)
            if spec is None:
                continue
            try:
                cls = resolve_controller(spec.get("target") or name)
                defaults = {f.name: f.default for f in dataclasses.fields(cls.Params)}
                ranges = search_space(cls.Params)
            except FlexbenchError:
                defaults, ranges = {}, {}
            params = spec.get("params", {})
            for key in sorted(set(defaults) | set(params)):
                value = params.get(key, defaults.get(key))
                default = defaults.get(key, "?")
                source = ("the Params default" if key not in params or value == default
                          else f"the suite {r.meta.get('source', '?')} (its [params] or params_files)")
                rows.append([_td(esc(r.name)), _td(f"<code>{esc(key)}</code>"), _td(esc(json.dumps(value, default=str))),
                             _td(esc(default)), _td(esc(source)), _td(esc(ranges.get(key, "")))])
        if not rows:
            return "<p class=note>No run of this controller among the sources.</p>"
        return table(["run", "parameter", "value", "default", "source", "search range"], rows, "parameters")

    def controller_page(self, name: str) -> None:
        root = "../"
        body = ["<h2>Parameters</h2>", self.parameters(name)]
        for d in self.sheets:
            if any(r["controller"] == name for r in d.rows):
                body += ["<h2>Datasheet</h2>", self.datasheet_table(d, root, name)]
                body += [self.figure(p, root) for p in d.figures if p.stem.startswith(f"bode_{slug(name)}_")]
        for r in self.runs:
            if r.standings is not None and any(s.controller == name for s in r.standings.table):
                body += [f"<h2>Leaderboard {esc(r.name)}</h2>", self.leaderboard(r, root, only=name)]
            body += [f"<h2>Results of {esc(r.name)} per scenario</h2>", self.aggregates(r, root, controller=name)]
        self.write(f"controller/{slug(name)}.html", page(f"Controller {name}", "".join(body), root))

    def scenario_page(self, name: str, r: RunSource, spec: dict) -> None:
        root = "../"
        rows = [[_td(f"<code>{esc(k)}</code>"), _td(esc(json.dumps(v, default=str)))] for k, v in spec.items()]
        body = [f"<p class=note>Of run {esc(r.name)} (<code>{esc(r.path)}</code>).</p>",
                table(["key", "value"], rows, "definition", sortable=False),
                "<h2>Results</h2>", self.aggregates(r, root, scenario=name)]
        body += [self.figure(p, root) for p in r.figures if name in p.stem and not p.stem.startswith("leaderboard")]
        self.write(f"scenario/{slug(name)}.html", page(f"Scenario {name}", "".join(body), root))

    def lists(self) -> None:
        rows = [[_td(self.ctrl_link(c, ""))] for c in self.controllers]
        self.write("controllers.html", page("Controllers", table(["controller"], rows, "controllers")))
        rows = [[_td(link(f"scenario/{slug(n)}.html", n)), _td(esc(s.get("family", ""))), _td(esc(r.name))]
                for n, (r, s) in self.scenarios.items()]
        self.write("scenarios.html", page("Scenarios", table(["scenario", "family", "run"], rows, "scenarios")))


def build_site(sources: tuple[list[RunSource], list[DatasheetSource]], out: Path) -> list[Path]:
    """Write the site into ``out``; returns every file written."""
    runs, sheets = sources
    site = _Site(runs, sheets, Path(out))
    site.copy_figures()
    site.index()
    site.lists()
    for c in site.controllers:
        site.controller_page(c)
    for name, (r, spec) in site.scenarios.items():
        site.scenario_page(name, r, spec)
    return site.written
