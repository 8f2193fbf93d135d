"""Where this checkout's shipped data lie: the repository folder holding `planner/`, `datasets/` and
`benchmarks/` (the package is installed editable from it)."""

from pathlib import Path

REPO_DIR = Path(__file__).resolve().parents[2]
DATASETS_DIR = REPO_DIR / "datasets"
BENCHMARKS_DIR = REPO_DIR / "benchmarks"
