"""The datasheet of a suite or a finished run: every controller at every pose, analysed and written.

For each controller of the suite (or run) and each model of its scenarios (the scenario of family
``nominal`` when there is one, else the model's first scenario), at each pose along the move:
the loop measured (:mod:`~flexbench.datasheet.experiment`), its frequency responses
(:mod:`~flexbench.datasheet.frf`), margins (:mod:`~flexbench.datasheet.margins`) and elastic modes
(:mod:`~flexbench.datasheet.modes`), and — when the controller declares ``linear_form()`` — the
model-based loop (:mod:`~flexbench.datasheet.linear`) and their difference; where that exceeds the
tolerance, the loop measured again at half the excitation's amplitude and the model judged in the
small-signal limit (:mod:`~flexbench.datasheet.amplitude`). Written:
``datasheet.md``, ``datasheet.csv`` (one row per controller x scenario x pose; for an arm of several
joints the worst joint's margins), ``datasheet.json`` (every joint, every line) and a Bode figure per
controller and scenario (``figures/bode_<controller>_<scenario>.png|svg|pdf``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FlexbenchError, ScenarioError
from ..harness import runtime_for
from ..results import atomic_write_text, read_rows
from ..scenario import ControllerSpec, Scenario, scenario_from_dict
from ..loading import load_suite
from .amplitude import ModelCheck, halved, small_signal
from .experiment import Measured, Pose, Protocol, measure
from .frf import LINEAR_DISTORTION, LoopResponse, estimate
from .linear import TOLERANCE, model_error, model_loops, plant_state_space
from .margins import Margins, margins
from .modes import Mode, fit_mode

__all__ = ["Source", "PoseSheet", "source_of", "datasheet", "write_datasheet", "CSV_COLUMNS", "PERIODIC_SPREAD"]

#: Relative period-to-period spread of S above which the response is not periodic (growing, or a
#: transient longer than the settling periods): no margins are computed from it.
PERIODIC_SPREAD = 0.01

CSV_COLUMNS = ("controller", "scenario", "model", "pose", "theta_pose", "status", "gain_margin_db",
               "gain_margin_lower_db", "phase_margin_deg", "delay_margin_s", "crossover_hz", "peak_sensitivity",
               "bandwidth_hz", "worst_joint", "distortion", "linear", "model_error", "model_agrees", "modes",
               "model_error_half", "model_error_zero", "nonlinearity", "distortion_half")


@dataclass(frozen=True)
class Source:
    """What a datasheet is of: the scenarios (one per model) and the controllers."""

    name: str
    scenarios: tuple[Scenario, ...]
    controllers: tuple[ControllerSpec, ...]


def _one_per_model(scenarios: Sequence[Scenario]) -> tuple[Scenario, ...]:
    chosen: dict[str, Scenario] = {}
    for s in scenarios:
        if s.model not in chosen or (s.family == "nominal" and chosen[s.model].family != "nominal"):
            chosen[s.model] = s
    return tuple(chosen.values())


def source_of(suite_or_dir: str, controllers: list[str] | None = None) -> Source:
    """The scenarios and controllers of a suite (built-in name or TOML) or of a run directory."""
    p = Path(suite_or_dir)
    if p.is_dir():
        meta, _ = read_rows(p)
        try:
            scen = [scenario_from_dict(d) for d in meta.get("scenarios", [])]
            specs = [ControllerSpec(c["name"], dict(c.get("params", {}))) for c in meta.get("controllers", [])]
        except (KeyError, TypeError, ValueError) as exc:
            raise ScenarioError(f"{p}: results.json does not describe its scenarios and controllers ({exc})") from None
        if not scen or not specs:
            raise ScenarioError(f"{p}: results.json names no scenarios or no controllers")
        if controllers is not None:
            known = {c.name: c for c in specs}
            bad = [c for c in controllers if c not in known]
            if bad:
                raise ScenarioError(f"--controllers: {bad[0]!r} is not a controller of {p}; it has: "
                                    f"{', '.join(known)}")
            specs = [known[c] for c in controllers]
        return Source(str(meta.get("suite", p.name)), _one_per_model(scen), tuple(specs))
    suite = load_suite(suite_or_dir, controllers=controllers)
    return Source(suite.name, _one_per_model(suite.scenarios), suite.controllers)


@dataclass
class JointSheet:
    """One joint's loop at one pose: its lines and what follows from them."""

    f: list[float]
    L: list[complex]
    S: list[complex]
    T: list[complex]
    f_theta: list[float]
    T_theta: list[complex]
    margins: Margins
    spread: float
    L_model: list[complex] | None = None
    S_model: list[complex] | None = None
    model_error: float = math.nan
    #: the small-signal test (only where model_error exceeds the tolerance): L at half the amplitude,
    #: the model error there and extrapolated to zero, and max |L - L_0| / (1 + |L_0|)
    L_half: list[complex] | None = None
    model_error_half: float = math.nan
    model_error_zero: float = math.nan
    nonlinearity: float = math.nan


def _worst_joint(key: str) -> property:
    """The largest finite value of a joint's ``key`` over the joints (nan: none)."""
    def worst(self) -> float:
        vals = [getattr(j, key) for j in self.joints if math.isfinite(getattr(j, key))]
        return max(vals) if vals else math.nan
    return property(worst, doc=f"The largest {key} over the joints (nan: none).")


@dataclass
class PoseSheet:
    """One controller on one scenario at one pose."""

    controller: str
    scenario: str
    model: str
    pose: str
    theta: list[float]
    status: str
    message: str
    joints: list[JointSheet] = field(default_factory=list)
    modes: list[Mode] = field(default_factory=list)
    distortion: float = math.nan
    distortion_half: float = math.nan

    @property
    def linear(self) -> bool:
        """Linear at the excitation: the distortion is small and, where measured, the loop departs from
        its small-signal limit by no more than the model check's tolerance."""
        return bool(self.distortion < LINEAR_DISTORTION and not self.nonlinearity > TOLERANCE)

    @property
    def worst(self) -> int:
        """The joint with the smallest delay margin (0-based)."""
        return int(np.argmin([j.margins.delay_margin_s for j in self.joints])) if self.joints else 0

    model_error = _worst_joint("model_error")
    model_error_half = _worst_joint("model_error_half")
    model_error_zero = _worst_joint("model_error_zero")
    nonlinearity = _worst_joint("nonlinearity")

    @property
    def check(self) -> ModelCheck:
        """The verdict on the model (at the excitation or in the small-signal limit)."""
        return ModelCheck(self.model_error, self.model_error_half, self.model_error_zero, self.distortion,
                          self.distortion_half)


def _loop(scenario: Scenario, spec: ControllerSpec, pose: Pose, protocol: Protocol
          ) -> tuple[Measured, LoopResponse | None, str, str]:
    """The excited episode and its responses: ``(measured, responses, status, message)``; the responses
    are None when the episode failed, and give no margins unless the status is ``ok`` (periodic)."""
    m = measure(scenario, spec, pose, protocol)
    ep = m.episode
    if ep.status != "ok":
        return m, None, ep.status, ep.message
    r = estimate(m.sine, protocol.periods, ep.tau_cmd, ep.telemetry["u_c"], ep.theta, ep.phi, m.theta_channels)
    spread = max(j.spread for j in r.joints)
    if not spread < PERIODIC_SPREAD:
        N = m.sine.period
        grow = np.sqrt(np.mean(ep.tau_cmd[-N:] ** 2)) / max(np.sqrt(np.mean(ep.tau_cmd[-2 * N:-N] ** 2)), 1e-300)
        k = scenario.delay
        applied, commanded = ep.tau[k:], ep.tau_cmd[:len(ep.tau_cmd) - k]
        saturated = bool(np.abs(applied - commanded).max() > 1e-9 * max(1.0, np.abs(commanded).max()))
        status = "growing" if grow > 1.2 else "saturated" if saturated else "not-periodic"
        why = ("the motor saturates (the loop grew until the torque limit held it: unstable at this pose)"
               if saturated else "the loop is unstable or still settling")
        return m, r, status, (f"the response is not periodic (spread {spread:.2g} between periods, torque rms "
                              f"x{grow:.3g} in the last period): {why}; no margins")
    return m, r, "ok", ep.message


def _analyse(scenario: Scenario, spec: ControllerSpec, pose: Pose, protocol: Protocol) -> PoseSheet:
    m, r, status, message = _loop(scenario, spec, pose, protocol)
    sheet = PoseSheet(spec.name, scenario.name, scenario.model, pose.label, [float(x) for x in m.theta],
                      status, message)
    if r is not None:
        sheet.distortion = r.distortion
    if status != "ok":
        return sheet
    rt = runtime_for(m.scenario)
    form = getattr(m.controller, "linear_form", None)
    plant = None
    if callable(form):
        plant = plant_state_space(rt.nominal, m.theta, scenario.measurement.layout(rt.plant_arm.n), rt.plant.dt)
        form = form()
    for j, jr in enumerate(r.joints):
        js = JointSheet(jr.f.tolist(), jr.L.tolist(), jr.S.tolist(), jr.T.tolist(), jr.f_theta.tolist(),
                        jr.T_theta.tolist(), margins(jr.f, jr.L, jr.S), jr.spread)
        if plant is not None:
            Lm, Sm = model_loops(plant, form, scenario.delay + scenario.measurement_delay, rt.plant.dt, jr.f, j)
            js.L_model, js.S_model, js.model_error = Lm.tolist(), Sm.tolist(), model_error(jr.L, Lm)
        sheet.joints.append(js)
    if sheet.model_error > TOLERANCE:
        _small_signal(sheet, scenario, spec, pose, protocol)
    # the n fastest oscillatory modes are the elastic ones (the slower ones: the links swinging on gravity)
    for f_open, _zeta, defl, _shape in rt.nominal.elastic_modes(m.theta)[:rt.plant_arm.n][::-1]:
        j = int(np.argmax(defl))
        jr = r.joints[j]
        sheet.modes.append(fit_mode(jr.f, jr.deflection, f_open / (2 * math.pi)))
    return sheet


def _small_signal(sheet: PoseSheet, scenario: Scenario, spec: ControllerSpec, pose: Pose, protocol: Protocol
                  ) -> None:
    """The loop measured again at half the amplitude and extrapolated to zero (recorded on ``sheet``'s
    joints; nothing when that measurement is not periodic: the model is then judged at the excitation)."""
    _, r, status, _ = _loop(scenario, spec, pose, halved(protocol))
    if status != "ok":
        return
    sheet.distortion_half = r.distortion
    for js, jr in zip(sheet.joints, r.joints):
        L0 = small_signal(js.L, jr.L)
        js.L_half = jr.L.tolist()
        js.model_error_half = model_error(jr.L, js.L_model)
        js.model_error_zero = model_error(L0, js.L_model)
        js.nonlinearity = model_error(js.L, L0)


def datasheet(source: Source, poses: Sequence[Pose], protocol: Protocol = Protocol(),
              progress: Callable[[int, int, str], None] | None = None) -> list[PoseSheet]:
    """Every controller x scenario x pose of ``source``, measured and analysed (in that order)."""
    todo = [(s, c, p) for c in source.controllers for s in source.scenarios for p in poses]
    out = []
    for i, (s, c, p) in enumerate(todo):
        if progress:
            progress(i, len(todo), f"{c.name} on {s.name} at {p.label}")
        out.append(_analyse(s, c, p, protocol))
    if progress:
        progress(len(todo), len(todo), "")
    return out


def _num(x: float) -> str:
    return repr(float(x)) if not math.isnan(x) else "nan"


def csv_row(s: PoseSheet) -> list[str]:
    """The CSV cells of one pose sheet, in :data:`CSV_COLUMNS` order."""
    modes = ";".join(f"{m.frequency_hz:.6g}Hz/{m.damping:.6g}" for m in s.modes)
    head = [s.controller, s.scenario, s.model, s.pose, ";".join(f"{x:.6g}" for x in s.theta), s.status]
    if not s.joints:
        return head + ["nan"] * 7 + ["", _num(s.distortion), "", "nan", "", modes] + ["nan"] * 4
    m = s.joints[s.worst].margins
    agrees = s.check.agrees
    return head + [_num(m.gain_margin_db), _num(m.gain_margin_lower_db), _num(m.phase_margin_deg),
                   _num(m.delay_margin_s), _num(m.crossover_hz), _num(m.peak_sensitivity), _num(m.bandwidth_hz),
                   str(s.worst + 1), _num(s.distortion), str(s.linear).lower(), _num(s.model_error),
                   "" if agrees is None else str(agrees).lower(), modes, _num(s.model_error_half),
                   _num(s.model_error_zero), _num(s.nonlinearity), _num(s.distortion_half)]


def csv_text(sheets: Sequence[PoseSheet]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for s in sheets:
        w.writerow(csv_row(s))
    return buf.getvalue()


def _fmt(x: float, spec: str) -> str:
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    return format(x, spec)


def markdown_text(source: Source, sheets: Sequence[PoseSheet], protocol: Protocol, command: str,
                  figures: Sequence[tuple[str, str]]) -> str:
    """The text of ``datasheet.md``."""
    p = protocol
    lines = [f"# flexbench datasheet: {source.name}", "",
             f"Made by `{command}`. Each controller's loop at each pose, measured as on hardware: the reference held at "
             f"the pose, a random-phase multisine of {p.torque_rms:g} N m rms per joint added to the motor torque"
             + (f" and of {p.theta_rms:g} rad rms to the link-angle measurement" if p.theta_rms else "")
             + f" (lines from {p.f_min:g} to {p.f_max:g} Hz on a {1 / p.period_s:g} Hz grid, {p.settle_periods} "
             f"period(s) of {p.period_s:g} s to settle, {p.periods} averaged), the real arm of the scenario, noise-free "
             "sensors. Definitions and the method: docs/datasheet.md.", "",
             "GM: upper gain margin; GM−: lower gain margin (a gain decrease that destabilises); PM: phase margin; "
             "DM: delay margin; Ms: peak input sensitivity; bandwidth: |S| crosses −3 dB; the loop is broken at the "
             "motor torque input (of the worst joint, by DM). Modes: the closed-loop frequency and damping ratio of "
             "each elastic mode (the nominal model's open-loop frequency in brackets). Model: max |L − L_model| / "
             f"(1 + |L_model|) against the controller's declared linear form on the nominal model (agrees: ≤ "
             f"{TOLERANCE:g}; above it the pose is measured again at half the amplitude and, where the error halves with "
             "it, the model is judged on the loop extrapolated to zero amplitude: the small-signal limit, where the "
             "linearisation is defined); distortion: unexcited over excited lines (linear below "
             f"{LINEAR_DISTORTION:g}, and within {TOLERANCE:g} of the small-signal limit where that was measured).", "",
             "| controller | scenario | pose | θ (rad) | status | GM (dB) | GM− (dB) | PM (deg) | DM (ms) | Ms | "
             "bandwidth (Hz) | modes: f (Hz), ζ | distortion | model |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in sheets:
        modes = "; ".join(f"{_fmt(m.frequency_hz, '.3g')}, {_fmt(m.damping, '.3f')} ({m.open_loop_hz:.3g})"
                          for m in s.modes) or "—"
        theta = ", ".join(f"{x:.3g}" for x in s.theta)
        if s.joints:
            m = s.joints[s.worst].margins
            model = s.check.words(s.linear)
            cells = [_fmt(m.gain_margin_db, ".2f"), _fmt(m.gain_margin_lower_db, ".2f"),
                     _fmt(m.phase_margin_deg, ".1f"), _fmt(1e3 * m.delay_margin_s, ".1f"),
                     _fmt(m.peak_sensitivity, ".2f"), _fmt(m.bandwidth_hz, ".3g"), modes, f"{s.distortion:.1e}", model]
        else:
            cells = ["—"] * 6 + [modes, _fmt(s.distortion, ".1e"), "—"]
        lines.append(f"| {s.controller} | {s.scenario} | {s.pose} | {theta} | {s.status} | " + " | ".join(cells) + " |")
    failed = [s for s in sheets if s.status != "ok"]
    if failed:
        lines += ["", "Not measured:", ""] + [f"- {s.controller} on {s.scenario} at {s.pose}: {s.status} — {s.message}"
                                              for s in failed]
    lines.append("")
    for stem, caption in figures:
        lines += [f"![{stem}](figures/{stem}.png)", "", f"*{caption}* ([SVG](figures/{stem}.svg), "
                  f"[PDF](figures/{stem}.pdf))", ""]
    return "\n".join(lines)


def _json(sheets: Sequence[PoseSheet]) -> str:
    def conv(v):
        if isinstance(v, complex):
            return [v.real, v.imag]
        if isinstance(v, float) and not math.isfinite(v):
            return repr(v)
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        return v

    return json.dumps({"units": {"f": "Hz", "delay_margin_s": "s", "gain_margin_db": "dB", "phase_margin_deg": "deg",
                                 "L, S, T": "complex [re, im], dimensionless"},
                       "sheets": [conv(asdict(s)) for s in sheets]}, indent=1)


def write_datasheet(out: Path, source: Source, sheets: Sequence[PoseSheet], protocol: Protocol,
                    command: str) -> list[Path]:
    """Write ``datasheet.md``, ``datasheet.csv``, ``datasheet.json`` and the Bode figures into ``out``."""
    from ..report.datasheet_figures import bode_figure
    from ..report.saving import save_figures

    out = Path(out)
    written: list[Path] = []
    drawns = []
    for c in source.controllers:
        for sc in source.scenarios:
            group = [s for s in sheets if s.controller == c.name and s.scenario == sc.name]
            if group:
                drawns.append(bode_figure(group))
    for paths in save_figures(drawns, out / "figures"):
        written += paths
    figs = [(d.name, d.caption) for d in drawns]
    md, csv_path, js = out / "datasheet.md", out / "datasheet.csv", out / "datasheet.json"
    atomic_write_text(csv_path, csv_text(sheets))
    atomic_write_text(js, _json(sheets))
    atomic_write_text(md, markdown_text(source, sheets, protocol, command, figs))
    return [md, csv_path, js, *written]


def check_source(source: Source) -> None:
    """Refuse, before anything runs, controllers that cannot be built (one line)."""
    from ..controllers.base import make_controller

    for c in source.controllers:
        try:
            make_controller(c.target, c.param_dict)
        except FlexbenchError as exc:
            raise type(exc)(f"controller {c.name!r}: {exc}") from None
