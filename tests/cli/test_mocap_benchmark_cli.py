"""`dnbv track --benchmark mocap`: the JSON on a tiny configuration (two LEGO trials, one of each
split, cut to half a second), and bad --mocap folders refused in one line, exit 2."""

import json
import shutil

import pytest

from planner.cli import main as cli
from planner.io.mocap import DEFAULT_MOCAP_DIR

LEGO = DEFAULT_MOCAP_DIR / "data" / "lego_assembly"


def run(capsys, argv):
    code = cli.main(["track", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.skipif(not LEGO.is_dir(), reason="the shared mocap folder is not here")
def test_the_mocap_benchmark_json_on_a_tiny_configuration(tmp_path, capsys):
    mocap = tmp_path / "mocap" / "lego_assembly"
    mocap.mkdir(parents=True)
    for name in ("Task1_Human1_trial1.txt.gz", "Task1_Human2_trial1.txt.gz"):
        shutil.copy(LEGO / name, mocap)
    argv = ["--benchmark", "mocap", "--mocap", str(tmp_path / "mocap"), "--duration", "0.5"]
    argv += ["--benchmark-dir", str(tmp_path / "bench"), "--policy", "paper", "--json"]
    code, out, err = run(capsys, argv)
    assert code == 0, err
    data = json.loads(out)
    assert data["benchmark"] == "mocap" and data["n_sequences"] == 2
    assert data["history_s"] == 30.0  # predictive's occlusion history: on for this benchmark unless --history
    assert [(s["name"], s["split"], s["participants"], s["duration_s"]) for s in data["sequences"]] == [
        ("lego1-task1", "tuning", ["LEGO-Human1"], 0.5),
        ("lego2-task1", "held-out", ["LEGO-Human2"], 0.5),
    ]
    assert len(data["runs"]) == 2 * 3  # two sequences × three starts × one policy
    for row in data["runs"]:
        assert row["participants"] and row["duration_s"] == 0.5 and row["frames"] == 15
        assert row["held_out"] == (row["split"] == "held-out")
    assert {(r["split"], r["policy"], r["runs"]) for r in data["summary"]} == {
        ("tuning", "paper", 3),
        ("held-out", "paper", 3),
    }
    assert sorted(p.name for p in (tmp_path / "bench" / "generated").glob("*.npz")) == [
        "lego1-task1.npz",
        "lego2-task1.npz",
    ]


@pytest.mark.parametrize("make, expected", [("missing", "folder not found"), ("empty", "no usable trials")])
def test_a_bad_mocap_folder_is_refused_in_one_line(tmp_path, capsys, make, expected):
    folder = tmp_path / "mocap"
    if make == "empty":
        (folder / "kth_handovers").mkdir(parents=True)
    code, out, err = run(
        capsys, ["--benchmark", "mocap", "--mocap", str(folder), "--benchmark-dir", str(tmp_path / "b")]
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"dnbv: error: {folder}") and expected in lines[0]


def test_the_random_benchmark_refuses_the_mocap_options_and_mocap_the_seeds(tmp_path, capsys):
    code, _, err = run(capsys, ["--benchmark", "random", "--mocap", str(tmp_path)])
    assert code == 2 and "--mocap: not used by --benchmark (random); it goes with --benchmark mocap" in err
    code, _, err = run(capsys, ["--benchmark", "mocap", "--seeds", "1"])
    assert code == 2 and "--seeds: not used by --benchmark mocap" in err
