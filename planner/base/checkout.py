"""Where this checkout's shipped data lie: the repository folder holding `planner/`, `datasets/` and
`benchmarks/` (the package is installed editable from it)."""

import importlib.util
import sys
from pathlib import Path

from planner.base.errors import InputError

REPO_DIR = Path(__file__).resolve().parents[2]
DATASETS_DIR = REPO_DIR / "datasets"
BENCHMARKS_DIR = REPO_DIR / "benchmarks"


def load_module(folder: str, name: str):
    """Import ``<folder>/<name>.py`` of this checkout by path (``benchmarks/`` and ``tests/`` are not
    installed, and another package, dash, ships a top-level module called ``benchmarks``)."""
    path = REPO_DIR / folder / f"{name}.py"
    if not path.is_file():
        raise InputError(f"{path}: not found; `dnbv bench` runs from a source checkout")
    spec = importlib.util.spec_from_file_location(f"dnbv_{folder}_{name}", path)
    if spec is None or spec.loader is None:
        raise InputError(f"{path}: not a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # before exec: dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def load_benchmark(name: str):
    """``benchmarks/<name>.py`` of this checkout (`load_module`)."""
    return load_module("benchmarks", name)
