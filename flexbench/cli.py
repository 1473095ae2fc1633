"""The ``flexbench`` command line: list, run, tune, view, identify, report, leaderboard, compare, datasheet,
site.

Only this module prints for the user and exits. Exit codes:

* 0 — done (``run``: every episode finished with status ``ok``);
* 2 — bad input or refused (a file, key, value, controller name, import path, output directory in
  use or not a run directory): one line on stderr naming it and what is allowed, nothing written;
* 3 — ``run``: the results are complete but some episodes did not finish ``ok`` (diverged, error,
  timeout; the table lists them) — also when every episode failed; ``tune``: the tuning is complete
  but no trial of some controller finished all its episodes ok; ``compare --fail-on-regression``:
  a significant regression;
* 130 — interrupted (Ctrl-C, SIGTERM): the finished episodes are kept (``--resume``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from . import interrupts
from .errors import FlexbenchError, InputError
from .executors import DEFAULT_BATCH

__all__ = ["main", "EXIT_OK", "EXIT_BAD_INPUT", "EXIT_FAILED_EPISODES", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_BAD_INPUT, EXIT_FAILED_EPISODES, EXIT_INTERRUPTED = 0, 2, 3, 130


def _nonnegative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v}: must be >= 0")
    return v


def _timeout(text: str) -> float:
    from .scenario import MAX_EPISODE_TIMEOUT

    v = _positive_float(text)
    if v > MAX_EPISODE_TIMEOUT:
        raise argparse.ArgumentTypeError(f"{text}: at most {MAX_EPISODE_TIMEOUT:g} s")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v}: must be >= 1")
    return v


def _directory(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: give a directory")
    return text


def _resume_command(argv: list[str], out: Path) -> str:
    """The command that finishes an interrupted run: the same options (controllers, parameters, seed,
    outputs) with ``--resume out`` in place of ``--out``."""
    import shlex

    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--out", "--resume"):
            skip = True
        elif not a.startswith(("--out=", "--resume=")):
            kept.append(a)
    return "flexbench " + shlex.join(kept + ["--resume", str(out)])


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0")
    return v


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends an option's default unless its help states it already, or it has none (``None``)."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        if "default" in text or action.default is None or action.default is argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:   # --help shows every option's default
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage by default)
        self.exit(2, f"flexbench: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="flexbench", description="Benchmark of controllers for elastic-joint robot arms.")
    p.add_argument("--version", action="version", version=f"flexbench {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    ls = sub.add_parser("list", help="models, controllers with their parameters, built-in suites; "
                                     "`list CONTROLLER`: every parameter with its meaning, unit, default and range")
    ls.add_argument("controller", nargs="?", help="a controller (registry name or package.module:Class)")
    r = sub.add_parser("run", help="run a suite (built-in name or TOML file)")
    r.add_argument("suite", help="built-in suite name (see `flexbench list`) or path to a suite .toml")
    r.add_argument("--out", type=_directory, help="output directory (default: results/<suite>)")
    r.add_argument("--controllers", help="comma-separated controllers to run instead of the suite's")
    r.add_argument("--seed", type=_nonnegative_int, help="suite seed, an integer >= 0 (episode seeds derive from it; default: the suite's seed)")
    r.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help="worker processes (default: all cores)")
    r.add_argument("--batch", type=_positive_int, default=DEFAULT_BATCH, metavar="N",
                   help=f"episodes of one controller and model structure stepped together (default {DEFAULT_BATCH}; "
                        "1: one episode at a time); the results do not depend on it")
    r.add_argument("--executor", default="process", help="process (default), serial or ray")
    r.add_argument("--address", help="address of an existing Ray cluster (with --executor ray; default: start a local one)")
    r.add_argument("--resume", metavar="DIR", type=_directory, help="complete the run in DIR: only the missing episodes run")
    r.add_argument("--max-episodes", type=_positive_int, default=5000, help="refuse larger suites without --yes")
    r.add_argument("--episode-timeout", type=_timeout, metavar="SECONDS",
                   help="wall-clock limit of one episode (default: the suite's episode_timeout, else 600 s); "
                        "an episode past it ends with status timeout")
    r.add_argument("--yes", action="store_true", help="run a suite larger than --max-episodes")
    r.add_argument("--no-recording", action="store_true", help="skip the Rerun recording")
    r.add_argument("--no-report", action="store_true",
                   help="skip report.md and the figures (`flexbench report DIR` makes them later)")
    r.add_argument("--decimate", type=_positive_int, default=1,
                   help="keep every k-th sample of the time series in the recording (default 1: all)")
    _params_options(r)
    t = sub.add_parser("tune", help="tune controllers with the same Optuna budget each (docs/tuning.md)")
    t.add_argument("suite", help="built-in suite name or path to a suite .toml (its [tune] table: docs/tuning.md)")
    t.add_argument("--trials", type=_positive_int, required=True, help="trials per controller (the equal budget)")
    t.add_argument("--out", type=_directory, help="tune directory (default: results/<suite>-tune)")
    t.add_argument("--controllers", help="comma-separated controllers to tune (default: the suite's)")
    t.add_argument("--seed", type=_nonnegative_int,
                   help="suite seed (the sampler's seed and the training seeds derive from it; default: the suite's seed)")
    t.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help="worker processes (default: all cores); the result does not depend on it")
    t.add_argument("--executor", default="process", help="process (default), serial or ray")
    t.add_argument("--address", help="address of an existing Ray cluster (with --executor ray; default: start a local one)")
    t.add_argument("--episode-timeout", type=_timeout, metavar="SECONDS",
                   help="wall-clock limit of one episode (default: the suite's episode_timeout, else 600 s)")
    t.add_argument("--max-episodes", type=_positive_int, default=200_000,
                   help="refuse a larger tuning (trials x scenarios x seeds x controllers) without --yes")
    t.add_argument("--yes", action="store_true", help="run a tuning larger than --max-episodes")
    t.add_argument("--resume", action="store_true",
                   help="continue the tuning in --out (the same command; other settings are refused)")
    _params_options(t)
    v = sub.add_parser("view", help="open a run directory or .rrd file in the Rerun viewer; two run directories "
                                    "A B: both overlaid (each controller of A and of B)")
    v.add_argument("path", nargs="+", help="run directory or .rrd file; or two run directories A B")
    v.add_argument("--scenario", help="only this scenario (writes DIR/<suite>.<scenario>.rrd and opens it)")
    i = sub.add_parser("identify", help="hammer-test identification of the shaping filter on a model")
    i.add_argument("model", help="model name (see `flexbench list`), chain:N, or MJCF path")
    i.add_argument("--eps", type=float, help="joint compliance eps = 1/k of the plant (rad/(N m); default: the model file's)")
    i.add_argument("--noise", type=float, default=1e-4, help="std of the theta measurement noise (rad)")
    i.add_argument("--seed", type=_nonnegative_int, default=0, help="seed of the measurement noise")
    i.add_argument("--out", type=_directory, default="results/identify", help="output directory (default: results/identify)")
    rp = sub.add_parser("report", help="regenerate report.md and figures of a run directory from its results")
    rp.add_argument("dir")
    rp.add_argument("--html", action="store_true",
                    help="also write the static results site of DIR into DIR/site (as `flexbench site DIR`; docs/site.md)")
    lb = sub.add_parser("leaderboard", help="robustness and performance score per controller of a finished run: "
                                             "leaderboard.md, leaderboard.csv and two figures (docs/leaderboard.md)")
    lb.add_argument("dir", nargs="+", help="a finished run directory whose scenarios have a family (e.g. "
                                           "results/leaderboard); several: one per arm, ranked across them too")
    lb.add_argument("--join", action="append", default=[], metavar="DIR",
                    help="add the controllers of another finished run of the same suite and seeds (e.g. your "
                         "controller run alone) to the board of DIR; repeatable")
    lb.add_argument("--across", metavar="OUT", default="results/leaderboard-arms",
                    help="with several run directories: where the ranking across them is written (default "
                         "results/leaderboard-arms)")
    lb.add_argument("--html", action="store_true",
                    help="also write the static results site of each DIR (its board, with --join's controllers) into "
                         "DIR/site (as `flexbench site DIR`; docs/site.md)")
    lb.add_argument("--bisect", nargs="?", const=-1, type=_positive_int, metavar="STEPS",
                    help="first locate each sweep's critical level by bisection between its grid points (runs "
                         "extra episodes at those levels only; default 3 steps) into DIR/critical.json")
    lb.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                    help="worker processes for --bisect (default: all cores); the result does not depend on it")
    lb.add_argument("--executor", default="process", help="for --bisect: process (default), serial or ray")
    ds = sub.add_parser("datasheet", help="frequency-domain datasheet of each controller's loop at poses along the move: "
                                          "datasheet.md, datasheet.csv, Bode figures (docs/datasheet.md)")
    ds.add_argument("suite", metavar="SUITE_OR_DIR", help="built-in suite name, suite .toml, or a finished run directory")
    ds.add_argument("--controllers", help="comma-separated controllers (default: all of the suite or run)")
    ds.add_argument("--pose", help="comma-separated poses along the move: start, mid, end or fractions 0..1 "
                                   "(default: start,mid,end)")
    ds.add_argument("--period", type=_positive_float, default=20.0, metavar="SECONDS",
                    help="period of the multisine (s; default 20): the frequency resolution is its inverse; two periods "
                         "settle, two are averaged")
    ds.add_argument("--out", help="output directory (default: results/<suite>-datasheet)")
    st = sub.add_parser("site", help="a static results site of run, leaderboard and datasheet directories, "
                                     "openable from disk (docs/site.md)")
    st.add_argument("dirs", nargs="+", metavar="DIR", help="run directories (with results.json) and datasheet directories")
    st.add_argument("--out", default="results/site", help="output directory (default: results/site)")
    c = sub.add_parser("compare", help="change of each metric between two run directories")
    c.add_argument("dir_a", help="baseline run directory")
    c.add_argument("dir_b", help="run directory to compare against the baseline")
    c.add_argument("--metrics", help="comma-separated metrics to compare (default: all but the machine-measured "
                                     "compute and wall times)")
    c.add_argument("--force", action="store_true",
                   help="compare runs of different suites, models or scenarios anyway (with a warning)")
    c.add_argument("--fail-on-regression", action="store_true",
                   help="exit with code 3 when B is significantly worse than A on a metric, or finished "
                        "fewer episodes")
    return p


# -- commands ----------------------------------------------------------------------------------


def _cmd_list(args) -> int:
    from .arm import builtin_models
    from .config import field_docs
    from .controllers import registry, search_space
    from .suitefile import builtin_suites

    if args.controller is not None:
        return _list_controller(args.controller)
    print("Models:")
    for name, desc in builtin_models().items():
        print(_fit(f"  {name:14s} {desc}"))
    print("\nControllers: parameter = default, its type, and the tuner's search range (tunable ones):")
    for name, cls in sorted(registry().items()):
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        print(_fit(f"  {name:22s} {doc}"))
        ranges = search_space(cls.Params)
        for fname, tname, default in field_docs(cls.Params):
            head = _fit(f"{fname} = {default!r}", _LIST_COLUMNS[0])
            row = f"      {head:{_LIST_COLUMNS[0]}s} {_fit(tname, _LIST_COLUMNS[1]):{_LIST_COLUMNS[1]}s}"
            print(_fit(f"{row} {ranges[fname]}" if fname in ranges else row.rstrip()))
    print("\nSuites:")
    for name, desc in builtin_suites().items():
        print(_fit(f"  {name:14s} {desc}"))
    from .drive import presets

    print("\nDrive presets (drive = \"<name>\"; docs/drive.md):")
    for name, p in presets().items():
        print(_fit(f"  {name:22s} {p['description']}"))
    return 0


def _list_controller(name: str) -> int:
    """``flexbench list CONTROLLER``: every parameter, its meaning (with its unit), default, type and
    search range, unabridged."""
    import textwrap

    from .config import field_docs, field_meanings
    from .controllers import conditional_ranges, resolve_controller, search_space

    cls = resolve_controller(name)
    doc = " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())
    print(f"{name}: {doc}" if doc else name)
    ranges, meanings = search_space(cls.Params), field_meanings(cls.Params)
    ranges.update({k: f"{r} when given, in place of {', '.join(rep)}"
                   for k, (r, rep) in conditional_ranges(cls.Params).items()})
    for fname, tname, default in field_docs(cls.Params):
        print(f"\n  {fname} = {default!r}    ({tname}; search range: {ranges.get(fname, 'not searched')})")
        for line in textwrap.wrap(meanings.get(fname) or "(undocumented)", 96):
            print(f"    {line}")
    return 0


#: Widths of the parameter columns of ``flexbench list`` (name = default, type); lines fit in 100.
_LIST_COLUMNS = (36, 28)
_LIST_WIDTH = 100


def _fit(text: str, width: int = _LIST_WIDTH) -> str:
    """``text`` cut to ``width`` characters (the last one an ellipsis when cut)."""
    return text if len(text) <= width else text[:width - 1] + "\u2026"


def _rate_text(rate: float) -> str:
    return f"{rate / 1e6:.2g}M" if rate >= 1e6 else f"{rate / 1e3:.3g}k" if rate >= 1e3 else f"{rate:.3g}"


#: Seconds of the identification stage before ``run`` shows its progress.
IDENTIFY_QUIET = 5.0


class _Progress:
    """A progress bar on a terminal, plain periodic lines otherwise (CI logs): episodes finished and,
    when the runner gives them, episode-steps done (they move while a batch runs), the rate and the ETA.
    The lines come a tenth of the time run apart, at least 1 s and at most ``every`` seconds: a few
    seconds' run shows its progress, a long one does not fill the log."""

    def __init__(self, stream=None, every: float = 30.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.every = every
        self.t0 = time.monotonic()
        self.last = -1e9
        self.start: tuple[int, int] | None = None
        self.unit = "episodes"

    def __call__(self, done: int, total: int, failures: int, running: tuple[int, float] = (0, 0.0),
                 steps: tuple[int, int] | None = None, unit: str = "episodes") -> None:
        now = time.monotonic()
        if unit != self.unit:          # a new stage (identification, then episodes): its own rate and ETA
            self.t0, self.start, self.last = now, None, -1e9
        self.unit = unit
        # progress by episode-steps when known (an episode's share of the work), else by episodes
        at, of = steps if steps is not None and steps[1] else (done, total)
        if self.start is None:
            self.start = (at, done)
        ran = at - self.start[0]
        rate = ran / (now - self.t0) if now > self.t0 and ran else 0.0
        eta = (of - at) / rate if rate else float("nan")
        eta_s = f"{eta:,.0f} s" if eta == eta else "?"
        n_run, oldest = running
        flight = f", {n_run} running" + (f" (longest {oldest:,.0f} s)" if oldest >= 5 else "") if n_run else ""
        work = f"{done}/{total} {unit}"
        if steps is not None and steps[1]:
            work += f", {at:,}/{of:,} episode-steps" + (f" ({_rate_text(rate)}/s)" if rate else "")
        elif rate:
            work += f" ({rate:.3g}/s)"
        finished = done == total
        # a stage before the episodes stops at its first failure: no failures to count
        status = f", {failures} failed{flight}" if unit == "episodes" else flight
        if self.tty:
            width = 30
            fill = int(width * at / max(of, 1))
            self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {work}{status}, "
                              f"ETA {eta_s}\033[K")
            if finished:
                self.stream.write("\n")
            self.stream.flush()
        elif now - self.last >= min(self.every, max(1.0, 0.1 * (now - self.t0))) or finished:
            self.stream.write(f"progress: {work}{status}, ETA {eta_s}\n")
            self.stream.flush()
            self.last = now


def _print_table(rows) -> None:
    from .report import aggregate

    aggs = aggregate(rows)
    ws = max([8] + [len(a["scenario"]) for a in aggs])
    wc = max([10] + [len(a["controller"]) for a in aggs])
    head = f"{'scenario':{ws}s} {'controller':{wc}s} {'finished':>8s} {'rms_error':>10s} {'max_error':>10s} " \
           f"{'max_after':>10s} {'resid_osc':>10s} {'peak_tau':>9s} {'us/step':>8s}"
    print(head)
    print("-" * len(head))
    def num(x: float, w: int = 10) -> str:
        return f"{x:>{w}.3g}" if x == x else f"{'—':>{w}s}"

    for a in aggs:
        cells = [num(a[f"{k}_mean"]) for k in ("rms_error", "max_error", "max_error_after_motion",
                                               "residual_oscillation")]
        print(f"{a['scenario']:{ws}s} {a['controller']:{wc}s} {a['n_ok']:>4d}/{a['n']:<3d} " + " ".join(cells)
              + f" {num(a['peak_torque_mean'], 9)} {num(a['compute_us_mean_mean'], 8)}")
    print("(means over the finished episodes; rad, N m, µs per control step)")
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        print(f"\n{len(failed)} episode(s) did not finish ok:")
        for r in failed[:20]:
            print(f"  {r['scenario']} / {r['controller']} / seed {r['seed']}: {r['status']} — {r.get('message', '')}")
        if len(failed) > 20:
            print(f"  ... and {len(failed) - 20} more (results.csv, columns status and message)")


def _params_options(p: argparse.ArgumentParser) -> None:
    """``--params FILE`` and ``--param CONTROLLER.KEY=VALUE`` (flexbench.paramsources), for every
    command that loads a suite."""
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="a file of [params.<controller>] tables (e.g. a tune's tuned.toml) over the suite's "
                        "[params]; repeatable, later ones win")
    p.add_argument("--param", action="append", default=[], metavar="CONTROLLER.KEY=VALUE",
                   help="one parameter over everything else, the value a TOML value (stochastic.q_scale=10, "
                        "pd-gravity.kp=[200,50]); repeatable")


def _controllers_option(text: str | None) -> list[str] | None:
    if text is None:
        return None
    controllers = [c.strip() for c in text.split(",") if c.strip()]
    if not controllers:
        raise _Usage("--controllers: give at least one controller name")
    return controllers


def _cmd_run(args) -> int:
    from .executors import EXECUTORS
    from .runner import run_suite
    from .scenario import check_name
    from .loading import load_suite

    controllers = _controllers_option(args.controllers)
    if args.executor not in EXECUTORS:
        raise _Usage(f"--executor {args.executor!r}: allowed: {', '.join(EXECUTORS)}")
    suite = load_suite(args.suite, seed=args.seed, controllers=controllers,
                       max_episodes=None if args.yes else args.max_episodes, params_files=args.params,
                       param_overrides=args.param)
    out = Path(args.resume or args.out or Path("results") / check_name(suite.name, "suite name"))
    t0 = time.perf_counter()
    banner = (f"suite {suite.name}: {len(suite.scenarios)} scenario(s) x {len(suite.controllers)} controller(s) x "
              f"{suite.seeds} seed(s) = {suite.n_episodes} episodes -> {out}")
    printed = []

    def progress(*a, **k) -> None:
        # The identification stage is shown once it has run IDENTIFY_QUIET s: an experiment that cannot
        # succeed (bad input) fails before that with its one line, a long stage still shows it moves.
        if k.get("unit") and time.perf_counter() - t0 < IDENTIFY_QUIET:
            return
        if not printed:          # the banner once everything is validated and the first episode starts
            print(banner, flush=True)
            printed.append(True)
        bar(*a, **k)

    bar = _Progress()
    res = run_suite(suite, out, jobs=args.jobs, executor=args.executor, address=args.address,
                    resume=args.resume is not None, progress=progress, record=not args.no_recording,
                    report=not args.no_report,
                    decimate=args.decimate, episode_timeout=args.episode_timeout, batch=args.batch)
    if res.interrupted:
        print(f"interrupted: {len(res.rows)} of {suite.n_episodes} episodes are in {out}; finish with "
              f"`{_resume_command(args.argv, out)}`", file=sys.stderr)
        return EXIT_INTERRUPTED
    _print_table(res.rows)
    files = ["results.csv", "results.json", "results.parquet"]
    if not args.no_recording:
        files.append(f"{suite.name}.rrd")
    if not args.no_report:
        files.append("report.md")
    print(f"\n{res.n_run} episode(s) run in {time.perf_counter() - t0:.1f} s; wrote "
          + ", ".join(str(out / f) for f in files if (out / f).exists()))
    if res.n_failed:
        print(f"{res.n_failed} of {len(res.rows)} episodes did not finish ok: exit code {EXIT_FAILED_EPISODES}",
              file=sys.stderr)
        return EXIT_FAILED_EPISODES
    return EXIT_OK


class _TuneProgress:
    """The tuner's progress: a line per controller's trials and best value, redrawn on a terminal,
    printed now and then otherwise."""

    def __init__(self, stream=None, every: float = 10.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.every = every
        self.last = -1e9
        self.batch_start: tuple[int, float, int] | None = None    # (batch, time, steps) when it was first seen

    def _rate(self, p, now: float) -> str:
        """The batch's episode-steps per second and the time it has left, once they are known."""
        if self.batch_start is None or self.batch_start[0] != p.batch:
            self.batch_start = (p.batch, now, p.steps[0])
        _, t0, s0 = self.batch_start
        rate = (p.steps[0] - s0) / (now - t0) if now > t0 else 0.0
        return f" ({_rate_text(rate)}/s, batch ETA {(p.steps[1] - p.steps[0]) / rate:,.0f} s)" if rate > 0 else ""

    def __call__(self, p) -> None:
        now = time.monotonic()
        each = ", ".join(f"{c} {d}/{p.trials}" + (f" (best {b:.4g})" if b == b else "")
                         for c, d, b in zip(p.controllers, p.done, p.best))
        ep = f"; batch {p.batch}/{p.n_batches}: {p.episodes[0]}/{p.episodes[1]} episodes" if p.episodes[1] else ""
        if p.episodes[1] and p.steps[1]:
            ep += f", {p.steps[0]:,}/{p.steps[1]:,} episode-steps" + self._rate(p, now)
        line = f"tune: {each}{ep}"
        finished = all(d >= p.trials for d in p.done)
        if self.tty:
            self.stream.write(f"\r{line}\033[K" + ("\n" if finished else ""))
            self.stream.flush()
        elif now - self.last >= self.every or finished:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.last = now


def _cmd_tune(args) -> int:
    import shlex

    from .executors import EXECUTORS
    from .scenario import check_name
    from .tune import plan_tuning, tune

    controllers = _controllers_option(args.controllers)
    if args.executor not in EXECUTORS:
        raise _Usage(f"--executor {args.executor!r}: allowed: {', '.join(EXECUTORS)}")
    plan = plan_tuning(args.suite, trials=args.trials, controllers=controllers, seed=args.seed,
                       params_files=args.params, param_overrides=args.param,
                       max_episodes=None if args.yes else args.max_episodes)
    out = Path(args.out or Path("results") / f"{check_name(plan.suite.name, 'suite name')}-tune")
    command = "flexbench " + shlex.join(args.argv)
    print(f"tune {plan.suite.name}: {', '.join(plan.controllers)}, {plan.trials} trials each (the same budget) "
          f"on {len(plan.scenarios)} scenario(s) x {plan.settings.seeds} seed(s), batches of {plan.settings.batch}"
          f" -> {out}", flush=True)
    t0 = time.perf_counter()
    try:
        res = tune(plan, out, jobs=args.jobs, executor=args.executor, address=args.address, resume=args.resume,
                   episode_timeout=args.episode_timeout, progress=_TuneProgress(), command=command)
    except KeyboardInterrupt:
        again = command if args.resume else f"{command} --resume"
        print(f"\ninterrupted: the finished trials are in {out / 'study.journal'}; continue with `{again}`",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"{'controller':20s} {'trials':>6s} {'best':>6s} {'objective':>10s} {'trial 0':>10s} {'failed':>6s} "
          f"{'invalid':>7s}")
    hopeless = []
    for c in plan.controllers:
        trials = res.trials[c]
        best = res.best(c)
        if best.status != "ok":
            hopeless.append(c)
        print(f"{c:20s} {len(trials):>6d} {best.number:>6d} {best.value:>10.4g} {trials[0].value:>10.4g} "
              f"{sum(t.status == 'failed' for t in trials):>6d} {sum(t.status == 'invalid' for t in trials):>7d}")
    print(f"(objective: mean over {plan.objective.n_episodes} training episodes of rms_error"
          + (f" + {plan.objective.torque_weight:g} x rms_torque" if plan.objective.torque_weight else "")
          + (f" + {plan.objective.failure_cost:g} if it fails the success criterion" if plan.objective.failure_cost
             else "")
          + f", rad; a failed episode costs {plan.objective.penalty:g})")
    print(f"\ntuned in {time.perf_counter() - t0:.1f} s; wrote " + ", ".join(str(p) for p in res.files
                                                                          if p.suffix in (".toml", ".json", ".png")))
    if hopeless:
        print(f"no trial of {', '.join(hopeless)} finished all its episodes ok: exit code {EXIT_FAILED_EPISODES}",
              file=sys.stderr)
        return EXIT_FAILED_EPISODES
    return EXIT_OK


def _cmd_view(args) -> int:
    from .recording import open_viewer

    if len(args.path) > 2:
        raise _Usage(f"view: {len(args.path)} paths; give one run directory or .rrd file, or two run directories")
    if len(args.path) == 2:
        from .products import write_overlay_recording

        a, b = (Path(p) for p in args.path)
        if args.scenario or not (a.is_dir() and b.is_dir()):
            raise _Usage("view A B: needs two run directories (and no --scenario)")
        print(open_viewer(write_overlay_recording(a, b)))
        return 0
    path = Path(args.path[0])
    if args.scenario:
        from .runner import write_scenario_recording

        if not path.is_dir():
            raise _Usage(f"--scenario needs a run directory, not {path}")
        path = write_scenario_recording(path, args.scenario)
    print(open_viewer(path))
    return 0


def _cmd_identify(args) -> int:
    from .arm import ArmOverrides, load_arm
    from .identify import IdentificationSpec, identify
    from .measurement import MeasurementSpec
    from .nominal import NominalModel
    from .report import identification_figures
    from .report.identification import save_spectra
    from .rundir import RunDir

    import math

    import numpy as np

    if args.eps is not None and not (args.eps > 0 and math.isfinite(args.eps)):
        raise _Usage(f"--eps {args.eps}: must be a finite number > 0")
    if not (args.noise >= 0 and math.isfinite(args.noise)):
        raise _Usage(f"--noise {args.noise}: must be a finite number >= 0")
    overrides = ArmOverrides(eps=args.eps) if args.eps is not None else ArmOverrides()
    arm = load_arm(args.model, overrides)
    nominal = NominalModel(load_arm(args.model, overrides))
    # The experiment first: when it cannot succeed, nothing is written.
    result = identify(arm, nominal, MeasurementSpec(("theta",), args.noise), arm.model.opt.timestep,
                      np.zeros(arm.n), IdentificationSpec(seed=args.seed))
    with RunDir(Path(args.out), "identify", option=f"--out {args.out}") as rundir:
        out = rundir.path
        rundir.clear()
        # identify.json (the shaping filter, _meta with units) and identify.npz (the spectra of Figs. 2-3)
        json_path, npz_path = save_spectra(out, "identify", result, model=args.model, eps=arm.eps.tolist(),
                                           noise_std=args.noise, seed=args.seed)
        figs = identification_figures(result, out)
        rundir.record([json_path, npz_path, *figs])
    sf = result.shaping
    for j in range(sf.n):
        print(f"joint {j + 1}: omega_n = {sf.omega_n[j]:.5g} rad/s, zeta = {sf.zeta[j]:.4g}, q = {sf.q[j]:.4g}, "
              f"b = {sf.b[j]:.5g}")
    print(f"wrote {json_path}, {npz_path}, " + ", ".join(str(p) for p in figs) + " (and .svg, .pdf)")
    return 0


def _cmd_report(args) -> int:
    from .report import write_report
    from .rundir import RunDir

    with RunDir(Path(args.dir), "run", "update", option=args.dir) as rundir:
        if args.html:
            _site_free(rundir)
        with rundir.track("figures", "identification"):
            path = write_report(rundir.path)
        rundir.record([path])
        site = _site_inside(rundir) if args.html else None
    print(f"wrote {path}" + (f"; the site: open {site}" if site else ""))
    return 0


def _site_free(rundir) -> None:
    """Refuse (before anything is written) a file in the run's ``site/`` that flexbench did not write."""
    out = rundir.path / "site"
    if out.is_dir():
        rundir.check_free(p.relative_to(rundir.path) for p in sorted(out.rglob("*")) if not p.is_dir())


def _site_inside(rundir, join=()) -> Path:
    """Write the static site of a run directory into its ``site/`` (the pages of `flexbench site`) and
    record its files in the run's manifest; returns its index.html."""
    from .site import build_site, read_sources

    _site_free(rundir)
    paths = build_site(read_sources([rundir.path], join), rundir.path / "site")
    rundir.record(paths)
    return rundir.path / "site" / "index.html"


def _cmd_leaderboard(args) -> int:
    from .report.leaderboard import write_leaderboard
    from .report.leaderboard_arms import across_arms, write_across
    from .rundir import RunDir

    if len(args.dir) > 1 and args.join:
        raise InputError("--join adds controllers to one board: give one run directory with it")
    if len(args.dir) > 1:
        across_arms([Path(d) for d in args.dir])          # refuse before anything is written
    for d in args.dir:
        with RunDir(Path(d), "run", "update", option=d) as rundir:
            if args.html:
                _site_free(rundir)
            if args.bisect is not None:
                from .critical import BISECTION_STEPS, bisect_run

                if args.join:
                    raise InputError("--bisect runs the board's own controllers: give it without --join")
                steps = BISECTION_STEPS if args.bisect == -1 else args.bisect
                rundir.record([bisect_run(rundir.path, steps=steps, jobs=args.jobs, executor=args.executor,
                                          progress=print)])
            with rundir.track("figures"):
                paths = write_leaderboard(rundir.path, echo=print, join=[Path(j) for j in args.join])
            rundir.record(paths)
            site = _site_inside(rundir, [Path(j) for j in args.join]) if args.html else None
        print(f"wrote {paths[0]}, {paths[1]} and " + ", ".join(str(p) for p in paths[2:] if p.suffix == ".png")
              + " (and .svg, .pdf)" + (f"; the site: open {site}" if site else ""))
    if len(args.dir) > 1:
        paths = write_across([Path(d) for d in args.dir], Path(args.across))
        print(Path(paths[0]).read_text().split("\n\n", 2)[-1].strip())
        print(f"wrote {paths[0]}, {paths[1]}")
    return 0


def _cmd_compare(args) -> int:
    from .compare import REGRESSION_EXIT_CODE, compare_runs, parse_metrics

    result = compare_runs(Path(args.dir_a), Path(args.dir_b), parse_metrics(args.metrics), force=args.force)
    for w in result.warnings:
        print(f"flexbench: WARNING: {w} (compared because of --force)", file=sys.stderr)
    print(result.text)
    if args.fail_on_regression and result.regressions:
        print(f"flexbench: {len(result.regressions)} regression(s) of B against A: "
              + "; ".join(result.regressions), file=sys.stderr)
        return REGRESSION_EXIT_CODE
    return 0


def _cmd_datasheet(args) -> int:
    import shlex

    from .datasheet import datasheet, parse_poses, source_of, write_datasheet
    from .datasheet.experiment import Protocol
    from .datasheet.sheet import check_source
    from .rundir import RunDir
    from .scenario import check_name

    poses = parse_poses(args.pose)
    source = source_of(args.suite, _controllers_option(args.controllers))
    check_source(source)
    out = Path(args.out or Path("results") / f"{check_name(source.name, 'suite name')}-datasheet")
    protocol = Protocol(period_s=args.period)
    command = "flexbench " + shlex.join(args.argv)

    t0 = time.monotonic()

    def progress(done: int, total: int, what: str) -> None:
        # each measurement is one excited episode of about the same length: the rate so far gives the ETA
        each = (time.monotonic() - t0) / done if done else 0.0
        pace = f" ({each:,.1f} s each, ETA {each * (total - done):,.0f} s)" if done and done < total else ""
        print(f"datasheet: {done}/{total} measured{pace}" + (f"; now {what}" if what else ""), file=sys.stderr,
              flush=True)

    with RunDir(out, "datasheet", option=f"--out {out}") as rundir:
        sheets = datasheet(source, poses, protocol, progress)
        rundir.clear()
        paths = write_datasheet(rundir.path, source, sheets, protocol, command)
        rundir.record(paths)
    print((out / "datasheet.md").read_text(encoding="utf-8").split("\n\n![")[0])
    print(f"\nwrote {paths[0]}, {paths[1]}, {paths[2]} and {sum(p.suffix == '.png' for p in paths)} Bode figures "
          "(.png, .svg, .pdf)")
    return 0


def _cmd_site(args) -> int:
    from .rundir import RunDir
    from .site import build_site, read_sources

    sources = read_sources([Path(d) for d in args.dirs])
    with RunDir(Path(args.out), "site", option=f"--out {args.out}") as rundir:
        rundir.clear()
        paths = build_site(sources, rundir.path)
        rundir.record(paths)
    print(f"wrote {len(paths)} files; open {Path(args.out) / 'index.html'}")
    return 0


class _Usage(FlexbenchError):
    pass


_COMMANDS = {"list": _cmd_list, "run": _cmd_run, "tune": _cmd_tune, "view": _cmd_view, "identify": _cmd_identify,
             "report": _cmd_report, "leaderboard": _cmd_leaderboard, "compare": _cmd_compare,
             "datasheet": _cmd_datasheet, "site": _cmd_site}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexbench`` command; returns the exit code."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:           # usage errors (one line, exit 2) and --help (exit 0)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    args.argv = list(sys.argv[1:] if argv is None else argv)
    restore = interrupts.install() if args.command in ("run", "tune") else (lambda: None)
    try:
        return _COMMANDS[args.command](args)
    except FlexbenchError as exc:
        print(f"flexbench: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("flexbench: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    finally:
        restore()


if __name__ == "__main__":
    sys.exit(main())
