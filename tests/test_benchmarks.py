"""Every benchmark script imports against the library as it is (a renamed function fails here,
not at the next `dnbv bench`); the figures themselves are printed by `dnbv bench`, never asserted."""

from pathlib import Path

import pytest

from planner.base.checkout import BENCHMARKS_DIR, load_benchmark

SCRIPTS = sorted(p.stem for p in Path(BENCHMARKS_DIR).glob("*.py") if p.stem != "__init__")


@pytest.mark.parametrize("name", SCRIPTS)
def test_benchmark_script_imports(name):
    module = load_benchmark(name)
    assert module.__name__.endswith(name)


def test_prediction_lead_runs_on_the_recorded_peoples_tuning_split(small_mocap_cache, capsys):
    lead = load_benchmark("prediction_lead")
    cache = small_mocap_cache
    argv = ["--benchmark", "mocap", "--benchmark-dir", str(cache.benchmark), "--mocap-dir", str(cache.mocap)]
    assert lead.main([*argv, "--leads", "0,6", "--settle", "5"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("1 tuning sequences of the recorded people × 3 starts")
    rows = [line.split()[0] for line in out.splitlines()[2:]]
    assert rows == ["paper", "predictive", "oracle", "told", "told"]
    assert lead.main([*argv, "--seeds", "0"]) == 2  # seeds are the random benchmark's


def test_prediction_lead_never_loads_a_held_out_sequence(monkeypatch, tmp_path):
    from planner.io import mocap_benchmark

    lead = load_benchmark("prediction_lead")
    tuning, held_out = (next(s for s in mocap_benchmark.SEQUENCES if s.split == x) for x in ("tuning", "held-out"))
    built = [(tuning, tmp_path / "tuning.npz"), (held_out, tmp_path / "held-out.npz")]
    monkeypatch.setattr(mocap_benchmark, "ensure_built", lambda folder, mocap_dir: built)
    loaded = []
    monkeypatch.setattr(mocap_benchmark, "load_sequence_cache", lambda path: (loaded.append(path), "occupancy", {}))
    ((frames, occupancy, starts),) = lead.mocap_tuning(tmp_path, None)
    assert loaded == [tmp_path / "tuning.npz"] and starts == [s - 1 for s in mocap_benchmark.STARTS]
