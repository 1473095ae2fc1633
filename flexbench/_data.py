"""Where the package data lives: ``models/`` (MJCF) and ``benchmarks/`` (suite files).

Installed, they are the subpackages ``flexbench.models`` and ``flexbench.benchmarks`` (pyproject.toml
maps the top-level folders onto them); from a plain source checkout on ``sys.path`` they are the
folders next to the ``flexbench`` package.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["data_dir"]


def data_dir(name: str) -> Path:
    """The directory of the data subpackage ``flexbench.<name>`` (``models`` or ``benchmarks``)."""
    try:
        return Path(str(resources.files(f"flexbench.{name}")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / name
