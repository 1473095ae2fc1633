"""What ``flexbench tune`` writes: ``tuned.toml``, ``tune.json`` and the convergence figure.

* ``tuned.toml`` — one ``[params.<controller>]`` table per controller with every parameter of its
  best trial (the suite's, the fixed and the searched ones), and comments: the command, the
  training episodes, the budget, the objective and each controller's best value. A suite reads it
  with ``params_files = ["tuned.toml"]``, ``flexbench run`` with ``--params tuned.toml``.
* ``tune.json`` — the settings and every trial of every controller: number, value, status, failed
  episodes, message, parameters, searched values.
* ``convergence.png|svg|pdf`` — the best objective so far against the trial number.

Every file is written atomically.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from ..results import atomic_write_text

__all__ = ["write_outputs", "toml_value", "tuned_toml"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def toml_value(v: Any) -> str:
    """``v`` (a parameter value: bool, int, float, str, list/tuple, dict) as a TOML value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)    # a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"{v!r} has no TOML form")


def _shown(source: str) -> str:
    """A suite file's path relative to the working directory when it lies below it (no home paths in
    files that are committed), else as it is."""
    try:
        return str(Path(source).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(source)


def _g(x: float) -> str:
    return f"{x:.4g}"


def tuned_toml(plan, trials: dict, command: str) -> str:
    """The text of ``tuned.toml``."""
    import optuna

    from .. import __version__

    s = plan.settings
    obj = plan.objective
    cost = ("rms_error" + (f" + {obj.torque_weight:g} x rms_torque" if obj.torque_weight else "")
            + (f" + {obj.failure_cost:g} if it fails the success criterion" if obj.failure_cost else ""))
    lines = [
        "# flexbench tune: the best parameters of each controller, every controller with the same budget",
        "# (docs/tuning.md). Regenerate with:",
        f"#   {command}" if command else "#   (run from Python)",
        (f"# suite {plan.suite.name} ({_shown(plan.suite.source)}); training scenarios: "
         f"{', '.join(x.name for x in plan.scenarios)}; {s.seeds} seed(s) each: {', '.join(map(str, plan.seeds))}"),
        (f"# budget: {plan.trials} trials per controller, in batches of {s.batch}; sampler: Optuna TPE "
         f"(multivariate, constant liar), seed {plan.sampler_seed} (with the controller's name and the trial "
         f"number), {s.startup_trials} random trials first"
         + ("; trial 0 = the suite's parameters" if s.try_base else "")),
        (f"# objective: mean over the {obj.n_episodes} training episodes of {cost} (rad); a failed episode "
         f"costs {obj.penalty:g}"),
        f"# flexbench {__version__}, Optuna {optuna.__version__}",
    ]
    for space in plan.spaces:
        c = space.controller
        done = trials[c]
        lines.append("")
        if not done:
            lines.append(f"# {c}: no finished trial")
            continue
        best = min(done, key=lambda t: (t.value, t.number))
        n_failed = sum(t.status == "failed" for t in done)
        n_invalid = sum(t.status == "invalid" for t in done)
        first = done[0]
        lines.append(f"# {c}: best of {len(done)} trials: trial {best.number}, objective {_g(best.value)} "
                     f"({best.status}); trial 0: {_g(first.value)}; {n_failed} trial(s) with failed episodes, "
                     f"{n_invalid} with invalid parameters")
        lines.append(f"# searched: {', '.join(d.name for d in space.dimensions)}")
        lines.append(f"[params.{_key(c)}]")
        for k in sorted(best.params):
            lines.append(f"{_key(k)} = {toml_value(best.params[k])}")
    return "\n".join(lines) + "\n"


def _json_number(x: float) -> Any:
    return x if math.isfinite(x) else str(x)


def write_outputs(out: Path, plan, trials: dict, command: str) -> list[Path]:
    """Write ``tuned.toml``, ``tune.json`` and the convergence figure to ``out``; returns the paths."""
    import optuna

    from .. import __version__
    from ..report.figures import convergence_figure, save

    out = Path(out)
    paths = [out / "tuned.toml", out / "tune.json"]
    atomic_write_text(paths[0], tuned_toml(plan, trials, command))
    body = {
        "flexbench": __version__, "optuna": optuna.__version__, "command": command,
        "suite": plan.suite.name, "source": plan.suite.source, "settings": plan.record(),
        "controllers": {
            c: {"best": (min(trials[c], key=lambda t: (t.value, t.number)).number if trials[c] else None),
                "trials": [{"number": t.number, "value": _json_number(t.value), "status": t.status,
                            "n_failed": t.n_failed, "message": t.message, "params": t.params,
                            "searched": t.searched} for t in trials[c]]}
            for c in plan.controllers},
    }
    atomic_write_text(paths[1], json.dumps(body, indent=1, default=str) + "\n")
    drawn = convergence_figure({c: [t.value for t in trials[c]] for c in plan.controllers}, plan.trials)
    paths += save(drawn, out)
    return paths
