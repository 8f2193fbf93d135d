"""The recorded people's built sequences read back for the app and the report
(`planner.io.mocap_benchmark.cached_sequences`): which caches are built, a sequence's frames and
people exactly as the build made them, the policies as the benchmark runs them, the report's
per-sequence timelines. One small cache (tests/mocap_cache.py), built once."""

from argparse import Namespace

import numpy as np
import pytest
from mocap_cache import SECONDS, SEQUENCE

from planner.base.errors import InputError
from planner.io import mocap_benchmark as mb
from planner.io.mocap import find_mocap
from planner.io.mocap_benchmark import cached_sequences
from planner.io.synth.recorded_people import person_capsules
from planner.tracking.policies import POLICIES, PolicySettings, run_policy


def test_the_status_says_built_missing_or_stale_and_never_builds(small_mocap_cache, tmp_path, monkeypatch):
    cache = small_mocap_cache
    (status,) = mb.cache_status(cache.benchmark, cache.mocap)
    assert (status.sequence.name, status.state, status.path) == (SEQUENCE, "built", cache.path)
    assert status.record["n_frames"] == round(SECONDS * 30)
    line = mb.status_line([status], cache.benchmark)
    assert line == f"1 of 1 recorded people's sequences built in {cache.benchmark}/generated"
    (missing,) = mb.cache_status(tmp_path / "empty", cache.mocap)
    assert missing.state == "missing" and not (tmp_path / "empty" / "generated").exists()  # nothing built
    assert "not built: all (`dnbv track --benchmark mocap` builds them" in mb.status_line([missing])
    monkeypatch.setattr(cached_sequences, "code_id", lambda: "other code")
    (stale,) = mb.cache_status(cache.benchmark, cache.mocap)
    assert stale.state == "stale" and f"stale: {SEQUENCE}" in mb.status_line([stale])
    with pytest.raises(InputError, match="folder not found"):
        mb.cache_status(cache.benchmark, tmp_path / "no-recordings")


def test_a_cached_sequence_has_the_caches_frames_and_the_builds_people(small_mocap_cache):
    cache = small_mocap_cache
    (status,) = mb.cache_status(cache.benchmark, cache.mocap)
    sequence = mb.CachedSequence(status.sequence, cache.path, cache.mocap)
    frames, occupancy, record = mb.load_sequence_cache(cache.path)
    assert (sequence.name, sequence.n_frames, sequence.rate_hz, sequence.keyframes) == (SEQUENCE, 15, 30.0, {})
    assert sequence.starts == mb.STARTS and sequence.participants == ("LEGO-Human1",)
    assert "LEGO-Human1 at south" in sequence.description
    for k in (0, 7, 14):
        np.testing.assert_array_equal(sequence.cached_frame(k).occluders, frames.frames[k].occluders)
        assert sequence.frame(k).name == f"{SEQUENCE}-{k:04d}" and sequence.frame(k).clouds == ()
    assert sequence.cached_frame(3).occluders.sum() > 0  # the person is seen
    # the people the frames were rendered with: placed again from the recordings as the build placed them
    (person,) = mb.place_actors(status.sequence, find_mocap(cache.mocap), SECONDS)
    starts, ends, radii, names = person_capsules(person)
    ((s, e, r, n),) = sequence.people(9)
    np.testing.assert_array_equal(s, starts[9])
    np.testing.assert_array_equal(e, ends[9])
    assert list(r) == list(radii) and n == names and "head" in n
    for k in (-1, 15, True):
        with pytest.raises(InputError, match="expected an index in 0..14"):
            sequence.people(k)


def test_a_cache_of_other_recordings_is_refused(small_mocap_cache, monkeypatch):
    cache = small_mocap_cache
    (status,) = mb.cache_status(cache.benchmark, cache.mocap)
    monkeypatch.setattr(cached_sequences, "sequence_digest", lambda *args: "another digest")
    with pytest.raises(InputError, match="built from other recordings"):
        mb.CachedSequence(status.sequence, cache.path, cache.mocap)


def test_the_policies_run_as_the_benchmark_runs_them(small_mocap_cache):
    cache = small_mocap_cache
    (status,) = mb.cache_status(cache.benchmark, cache.mocap)
    sequence = mb.CachedSequence(status.sequence, cache.path, cache.mocap)
    settings = sequence.policy_settings(m0=4)
    assert settings == PolicySettings(m0=4, history_s=mb.HISTORY_S)
    runs = sequence.run_policies(10, POLICIES, settings)
    assert list(runs) == list(POLICIES)
    frames, occupancy, _ = mb.load_sequence_cache(cache.path)
    for policy, run in runs.items():
        expected = run_policy(policy, frames, 10, settings, occupancy)
        np.testing.assert_array_equal(run.held, expected.held)
        np.testing.assert_array_equal(run.occluded, expected.occluded)
        assert len(run.held) == 15 and run.moves == expected.moves


def test_the_reports_timelines_run_each_built_sequence_from_one_start(small_mocap_cache, tmp_path):
    from planner.report import tracking_report

    cache = small_mocap_cache
    timelines = mb.sequence_timelines(cache.benchmark, cache.mocap, ("paper", "predictive"))
    ((name, (split, start, runs)),) = timelines.runs.items()
    assert (name, split, start, list(runs)) == (SEQUENCE, "tuning", mb.STARTS[0] - 1, ["paper", "predictive"])
    assert timelines.seconds > 0 and timelines.note.startswith("1 of 1 ")
    figure = tracking_report.figure_sequence_timelines(timelines, tmp_path / "mocap.png")
    assert figure == "mocap.png" and (tmp_path / figure).is_file()
    lines = tracking_report.mocap_markdown(timelines, "", {"mocap_timelines": "figures/mocap.png"})
    assert lines[0] == "### The recorded people's sequences"
    row = next(line for line in lines if line.startswith(f"| {SEQUENCE} |"))
    paper = runs["paper"]
    assert row.startswith(f"| {SEQUENCE} | tuning | 11 | {100 * paper.occluded.mean():.0f} %, {len(paper.moves)} |")
    assert "![recorded people's timelines](figures/mocap.png)" in lines
    results = tracking_report.mocap_results(timelines)
    assert [(r["sequence"], r["policy"]) for r in results] == [(SEQUENCE, "paper"), (SEQUENCE, "predictive")]
    # not run: the one line alone
    assert tracking_report.mocap_markdown(None, "not built", {}) == [
        "### The recorded people's sequences",
        "",
        "not built",
        "",
    ]


def test_the_report_runs_them_only_when_asked(small_mocap_cache, tmp_path):
    from planner.cli.report_command import _report_mocap_timelines

    cache = small_mocap_cache
    options = {"mocap_benchmark_dir": str(cache.benchmark), "mocap": str(cache.mocap), "m0": 3, "policy": "paper"}
    timelines, note = _report_mocap_timelines(Namespace(**options, mocap_timelines=False, mocap_build=False))
    assert timelines is None and note.startswith("1 of 1 ") and "`dnbv report --mocap-timelines`" in note
    timelines, note = _report_mocap_timelines(Namespace(**options, mocap_timelines=True, mocap_build=False))
    assert note == "" and list(timelines.runs[SEQUENCE][2]) == ["paper"]
    empty = {**options, "mocap_benchmark_dir": str(tmp_path)}
    timelines, note = _report_mocap_timelines(Namespace(**empty, mocap_timelines=True, mocap_build=False))
    assert timelines is None and "0 of 1" in note and "not built: all" in note
    missing = {**options, "mocap": str(tmp_path / "none")}
    timelines, note = _report_mocap_timelines(Namespace(**missing, mocap_timelines=True, mocap_build=False))
    assert timelines is None and note.startswith("The recorded people's sequences: not shown (") and "not found" in note
    # `dnbv evaluate --report` has none of the options: the line says what is built
    assert _report_mocap_timelines(Namespace(m0=3, policy="all", mocap=str(cache.mocap)))[0] is None
