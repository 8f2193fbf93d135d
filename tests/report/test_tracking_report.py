"""The tracking policies in the report (planner/tracking_report.py): runs, timelines, the
benchmark's summary, and `dnbv report --policy / --benchmark-results`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from frames import frames_with, reachable

from planner.base.errors import InputError
from planner.report import tracking_report
from planner.tracking.policies import POLICIES


@pytest.fixture(scope="module")
def runs(base_frame):
    views = reachable(base_frame)
    near = [int(v) for v in np.argsort(base_frame.geodesic[views[10]])[:5]]
    frames = frames_with(base_frame, [[]] * 10 + [near] * 40 + [[]] * 20)
    occluders = [np.zeros((0, 3))] * len(frames.frames)
    return frames, tracking_report.policy_runs(frames, occluders, (views[10] + 1, 999, views[0] + 1))


def test_policy_runs_cover_every_reachable_start_and_policy(runs, base_frame):
    frames, by_start = runs
    assert list(by_start) == [reachable(base_frame)[10], reachable(base_frame)[0]]  # 999: no such view, skipped
    for by_policy in by_start.values():
        assert tuple(by_policy) == POLICIES
    strips = tracking_report.timeline_rows(by_start[reachable(base_frame)[10]]["paper"])
    run = by_start[reachable(base_frame)[10]]["paper"]
    assert strips.shape == (2, 70) and np.array_equal(strips[0], run.occluded)
    assert strips[1, run.moves[0][0]] == 1 and strips[1].sum() == (run.held < 0).sum() + len(run.moves)


def test_figures_and_markdown(runs, tmp_path):
    from PIL import Image

    frames, by_start = runs
    summary = [
        {"split": s, "policy": p, "runs": 3, "occluded_fraction": 0.1 * i, "moves": i, "collisions": 0}
        for s in ("tuning", "held-out")
        for i, p in enumerate(POLICIES)
    ]
    names = {
        "timelines": "figures/" + tracking_report.figure_timelines(by_start, 30.0, tmp_path / "t.png"),
        "benchmark": "figures/" + tracking_report.figure_benchmark(summary, tmp_path / "b.png"),
    }
    for name in ("t.png", "b.png"):
        with Image.open(tmp_path / name) as image:
            assert image.format == "PNG" and image.size[0] > 400
    text = "\n".join(tracking_report.markdown(by_start, names, summary, "made-up"))
    assert "figures/t.png" in text and "figures/b.png" in text and "held-out (3 runs per policy)" in text
    for policy in POLICIES:
        assert policy in text
    assert len(tracking_report.results_json(by_start, summary)["runs"]) == 2 * len(POLICIES)


def test_read_benchmark_names_the_file(tmp_path):
    good = tmp_path / "bench.json"
    good.write_text(
        json.dumps(
            {"runs": [], "summary": [{"split": "tuning", "policy": "paper", "occluded_fraction": 0.1, "moves": 1}]}
        )
    )
    assert tracking_report.read_benchmark(good)[0]["policy"] == "paper"
    for text, why in (("{", "not a JSON"), ('{"summary": []}', "expected the output"), ("[1]", "expected the output")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(InputError, match=why) as error:
            tracking_report.read_benchmark(bad)
        assert str(bad) in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(InputError, match="not found"):
        tracking_report.read_benchmark(tmp_path / "missing.json")
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"benchmark": "other", "summary": json.loads(good.read_text())["summary"]}))
    with pytest.raises(InputError, match="benchmark 'other'"):
        tracking_report.read_benchmark(unknown)


def test_the_report_names_the_benchmark_it_was_given(tmp_path):
    """A random benchmark's file (no ``benchmark`` key) and a mocap one get their own headings."""
    row = {"split": "held-out", "policy": "paper", "occluded_fraction": 0.011, "moves": 0.9, "runs": 18}
    for kind, heading in (("random", "The benchmark of dynamic scenes"), ("mocap", "The recorded people's benchmark")):
        path = tmp_path / f"{kind}.json"
        data = {"summary": [row]} if kind == "random" else {"benchmark": "mocap", "n_sequences": 12, "summary": [row]}
        path.write_text(json.dumps(data))
        summary = tracking_report.read_benchmark(path)
        assert summary[0]["benchmark"] == kind
        text = "\n".join(tracking_report.markdown({}, {"benchmark": "b.png"}, summary, "dynamic"))
        assert f"### {heading}" in text and "held-out (18 runs per policy)" in text


def test_dnbv_report_plots_the_policies_and_a_benchmark_file(built_datasets, tmp_path, capsys):
    from planner.cli.main import main

    results = tmp_path / "bench.json"
    summary = [
        {"split": "held-out", "policy": p, "runs": 15, "occluded_fraction": 0.05, "moves": 1.0} for p in POLICIES
    ]
    results.write_text(json.dumps({"runs": [], "summary": summary}))
    scenes = "scene1,scene2"
    argv = ["report", str(tmp_path / "r"), "--scenes", scenes, "--tracking", "full", "--policy", "all"]
    assert main([*argv, "--benchmark-results", str(tmp_path / "missing.json")]) == 2
    assert "missing.json: benchmark results not found" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # refused before any work or output
    assert main([*argv, "--benchmark-results", str(results), "--json"]) == 0, capsys.readouterr().err
    text = (tmp_path / "r" / "report.md").read_text()
    assert "## Tracking with the arm in real time" in text and "figures/policy_timelines.png" in text
    assert "figures/policy_benchmark.png" in text and (tmp_path / "r" / "figures" / "policy_timelines.png").is_file()
    saved = json.loads((tmp_path / "r" / "results.json").read_text())["policies"]
    assert {r["policy"] for r in saved["runs"]} == set(POLICIES) and len(saved["benchmark"]) == len(POLICIES)


def test_dnbv_report_draws_the_recorded_peoples_timelines_when_asked(built_datasets, small_mocap_cache, tmp_path):
    """`--mocap-timelines`: a table row, a panel per built sequence and its runs in results.json;
    without it, one line on what is built."""
    from planner.cli.main import main

    cache = small_mocap_cache
    mocap = ["--mocap-benchmark-dir", str(cache.benchmark), "--mocap", str(cache.mocap)]
    argv = [
        "report",
        str(tmp_path / "r"),
        "--scenes",
        "scene1,scene2",
        "--tracking",
        "none",
        "--policy",
        "paper",
        *mocap,
    ]
    assert main([*argv, "--mocap-timelines"]) == 0
    text = (tmp_path / "r" / "report.md").read_text()
    assert "### The recorded people's sequences" in text and "| lego1-task1 | tuning | 11 | " in text
    assert "figures/mocap_timelines.png" in text and (tmp_path / "r" / "figures" / "mocap_timelines.png").is_file()
    saved = json.loads((tmp_path / "r" / "results.json").read_text())["mocap_sequences"]
    assert [(r["sequence"], r["policy"]) for r in saved] == [("lego1-task1", "paper")]
    assert main(argv) == 0
    text = (tmp_path / "r" / "report.md").read_text()
    assert "1 of 1 recorded people's sequences built in" in text and "`dnbv report --mocap-timelines`" in text
    assert "| lego1-task1 |" not in text
