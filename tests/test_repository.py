"""What the repository never holds: data built from the shared recordings or the specs (the
datasets' generated scenes, the random benchmark, the recorded people's caches) is git-ignored,
so `git add -A` cannot commit it (../shared's data stays there, with its licences)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILT = (
    "datasets/generated/dynamic/frame_0000/kinect_1.png",
    "datasets/benchmark/generated/seed_00/sequence.json",
    "datasets/benchmark-mocap/generated/adl001-south.npz",
    "datasets/benchmark-mocap/generated/.lock",
)


@pytest.mark.skipif(not (ROOT / ".git").exists() or not shutil.which("git"), reason="not a git checkout")
@pytest.mark.parametrize("path", BUILT)
def test_built_data_is_git_ignored(path):
    done = subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, f"{path} is not git-ignored: {done.stderr}"
