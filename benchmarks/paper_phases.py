"""Where the time of ``flexbench run paper`` goes: the run's phases wrapped in timers (wall seconds,
and CPU seconds of this process and of the workers it waited for), and with ``--figure RUN_DIR`` the
CPU of saving one figure with and without a layout engine left after the first format.

    python benchmarks/paper_phases.py [--out DIR]
    PYTHONPATH=OTHER_TREE python benchmarks/paper_phases.py       # the same for another source tree
    python benchmarks/paper_phases.py --figure results/paper       # needs a finished paper run

The phases are timed in one run (a shared machine: compare runs made under the same load).
"""

from __future__ import annotations

import argparse
import functools
import io
import resource
import sys
import tempfile
import time
from pathlib import Path


def _cpu() -> tuple[float, float]:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime, b.ru_utime + b.ru_stime


def _timed(mod, name: str) -> None:
    f = getattr(mod, name)

    @functools.wraps(f)
    def g(*a, **k):
        t, c0 = time.perf_counter(), _cpu()
        try:
            return f(*a, **k)
        finally:
            c1 = _cpu()
            print(f"{name:20s} wall {time.perf_counter() - t:6.2f}  cpu self {c1[0] - c0[0]:5.2f} "
                  f"workers {c1[1] - c0[1]:5.2f}")

    setattr(mod, name, g)


def phases(out: str) -> None:
    t0 = time.perf_counter()
    import flexbench.cli as cli
    import flexbench.products as products
    import flexbench.recording as recording
    import flexbench.report as report
    import flexbench.runner as runner

    # _run_episodes: the episodes and, on the same workers after them, the eigenvalue analyses;
    # write_report: the figures saved while drawn, and the recording written meanwhile (inside it)
    for mod, name in [(runner, "identify_suite"), (runner, "_run_episodes"),
                      (products, "paper_analysis"), (report, "write_report"), (recording, "write_recording")]:
        _timed(mod, name)
    cli.main(["run", "paper", "--out", out, "--jobs", "2"])
    c = _cpu()
    print(f"total wall {time.perf_counter() - t0:.2f}; cpu self {c[0]:.2f} workers {c[1]:.2f}")


def figure_cpu(run_dir: str, rounds: int = 6) -> None:
    from flexbench.report import figures as F
    from flexbench.results import read_rows, representative_series

    _, rows = read_rows(Path(run_dir))
    nominal = [e for e in representative_series(Path(run_dir), rows) if e.scenario == "nominal"]

    def save(drawn, placeholder: bool) -> None:
        with F._style() as plt:
            for ext in F.FORMATS:
                drawn.figure.savefig(io.BytesIO(), format=ext, dpi=200, metadata=F._METADATA[ext])
                if placeholder:
                    drawn.figure.set_layout_engine("none")
                else:
                    with plt.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
                        drawn.figure.set_layout_engine(None)
            plt.close(drawn.figure)

    F.close(F.tracking_figure(nominal, "warm"))
    res: dict[bool, list[float]] = {True: [], False: []}
    for r in range(rounds):
        for placeholder in ((True, False) if r % 2 else (False, True)):
            d = F.tracking_figure(nominal, "x")
            c = time.process_time()
            save(d, placeholder)
            res[placeholder].append(time.process_time() - c)
    print(f"one figure's three files, CPU s (min of {rounds}): layout engine 'none' (placeholder) "
          f"{min(res[True]):.3f}, None {min(res[False]):.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="run directory (default: a temporary one)")
    ap.add_argument("--figure", metavar="RUN_DIR", help="time one figure's saving instead")
    args = ap.parse_args()
    if args.figure:
        figure_cpu(args.figure)
        return
    with tempfile.TemporaryDirectory() as tmp:
        phases(args.out or str(Path(tmp) / "paper"))


if __name__ == "__main__":
    sys.exit(main())
