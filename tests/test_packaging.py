"""The wheel's package list covers every subpackage and every suite file a built-in suite reads, so that
``pip install .`` (not editable) runs what the checkout runs."""

from __future__ import annotations

import tomllib
from fnmatch import fnmatch
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_packaged():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "flexbench").rglob("__init__.py")}
    assert found <= listed, f"not in pyproject's packages: {sorted(found - listed)}"


def test_every_file_a_suite_reads_is_package_data():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = conf["flexbench"]
    pkg = ROOT / "flexbench"
    for f in [*(pkg / "suites").rglob("*.toml"), *(pkg / "suites").rglob("*.csv")]:
        rel = f.relative_to(pkg)
        # a setuptools package-data glob matches within its own directory only
        ok = any(Path(p).parent == rel.parent and fnmatch(rel.name, Path(p).name) for p in patterns)
        assert ok, f"flexbench/{rel} is not package data ({patterns})"


def test_the_wheel_holds_flexbench_only():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert all(p == "flexbench" or p.startswith("flexbench.") for p in conf["packages"])
    assert "flexbench.benchmarks" not in conf["packages"] and "benchmarks" not in conf.get("package-dir", {}).values()
    assert not (ROOT / "benchmarks" / "__init__.py").exists()       # the scripts are not a package


# Modules flexbench imports only behind a guard (optional extras: ray, gym, rl; pyarrow for parquet).
_OPTIONAL = {"ray", "gymnasium", "pyarrow", "stable_baselines3"}
_DIST = {"mujoco": "mujoco", "numpy": "numpy", "scipy": "scipy", "control": "control",
         "rerun": "rerun-sdk", "matplotlib": "matplotlib", "osqp": "osqp", "optuna": "optuna", "filelock": "filelock",
         "fontTools": "fonttools"}


def test_every_third_party_import_is_a_dependency():
    import re
    import sys

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {re.split(r"[<>=!~\[ ]", d, maxsplit=1)[0].lower() for d in deps}
    import ast

    imported = set()
    for f in (ROOT / "flexbench").rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                imported.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    third = {m for m in imported if m not in sys.stdlib_module_names and m not in {"flexbench", "__future__"}}
    for m in sorted(third - _OPTIONAL):
        assert m in _DIST, f"flexbench imports {m!r} at module level: add it to pyproject's dependencies"
        assert _DIST[m] in names, f"{m!r} is imported but {_DIST[m]!r} is not a dependency"
