"""docs/api.md's example runs as written: its ``python`` blocks, in order, in one namespace, in a fresh
working directory (so the page cannot drift from the code)."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_api_page_runs(tmp_path, monkeypatch, capsys):
    blocks = python_blocks(DOC.read_text())
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"docs/api.md block {i + 1}", "exec"), namespace)   # noqa: S102
    out = capsys.readouterr().out
    assert "paper ['nominal', 'mismatch'" in out or "paper [" in out
    assert (tmp_path / "runs" / "paper" / "results.csv").is_file()
    assert (tmp_path / "runs" / "paper" / "error.png").stat().st_size > 1000
