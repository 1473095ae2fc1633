"""Figures saved side by side in worker processes (flexbench.report.saving): the same bytes as
saved here and a failure returned per figure (report.md the same either way: tests/test_report.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexbench.report.figures import FORMATS, convergence_figure, save
from flexbench.report.saving import Saver, save_all


def _drawn(k: int):
    return convergence_figure({"pd-gravity": [0.3, 0.2 - 0.01 * k, 0.25], "composite": [0.5, 0.1, 0.05]}, 3,
                              name=f"conv{k}")


def test_figures_saved_by_workers_are_the_bytes_saved_here(tmp_path):
    here = [save(_drawn(k), tmp_path / "here") for k in range(3)]
    there = save_all([_drawn(k) for k in range(3)], tmp_path / "pool", jobs=2)
    assert [[p.name for p in ps] for ps in there] == [[p.name for p in ps] for ps in here]
    assert [p.suffix[1:] for p in there[0]] == list(FORMATS)
    for a, b in zip(here, there):
        for p, q in zip(a, b):
            assert p.read_bytes() == q.read_bytes(), q


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_figure_that_cannot_be_saved_is_returned_as_its_error(tmp_path, jobs):
    blocked = tmp_path / "blocked"
    blocked.write_text("a file where the figures' directory would be")
    res = save_all([_drawn(0)], blocked, jobs=jobs) + save_all([_drawn(1), _drawn(2)], tmp_path / "ok", jobs=jobs)
    assert isinstance(res[0], OSError)
    assert all(isinstance(r, list) and all(Path(p).is_file() for p in r) for r in res[1:])


_SAVER = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_saving import _drawn
from flexbench.report.saving import Saver
drawn = [_drawn(k) for k in range(3)]        # all drawn before the pool forks, as the report does
with Saver(Path({out!r}), jobs=2) as saver:
    saver.submit(drawn[0])
    first = saver.results()
    saver.submit(drawn[1])
    saver.submit(drawn[2])
    rest = saver.results()
    assert saver.results() == []
print([[p.name for p in ps] for ps in first + rest])
"""


def test_a_saver_collects_its_figures_in_rounds_from_one_pool(tmp_path):
    # Submitted one by one, collected in two rounds from one pool: the same bytes as saved here, in
    # the order submitted. Drawn before the first submit (the pool forks then), as the report does: a
    # figure drawn once the pool runs can come out laid out differently in its SVG and PDF
    # (matplotlib state; this test's earlier version, which drew the later figures after the fork,
    # failed so in a full test run, and 1 of 7 paper runs did).
    import subprocess
    import sys

    code = _SAVER.format(tests=str(Path(__file__).parent), out=str(tmp_path / "pool"))
    names = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    here = [save(_drawn(k), tmp_path / "here") for k in range(3)]
    assert names.strip() == str([[p.name for p in ps] for ps in here])
    for ps in here:
        for p in ps:
            assert p.read_bytes() == (tmp_path / "pool" / p.name).read_bytes(), p.name
