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
    patterns = conf["flexbench.benchmarks"]
    bench = ROOT / "benchmarks"
    for f in list(bench.rglob("*.toml")):
        rel = f.relative_to(bench)
        # a setuptools package-data glob matches within its own directory only
        ok = any(Path(p).parent == rel.parent and fnmatch(rel.name, Path(p).name) for p in patterns)
        assert ok, f"benchmarks/{rel} is not package data ({patterns})"
