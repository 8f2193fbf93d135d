"""`dnbv track`: every option, in every mode, either takes effect or is refused in one line before
any work (`--policy P --mode full --decisions FILE` exited 0 and wrote nothing).

The options are enumerated from the argparse parser itself, so an option added without being
classified (`planner.cli.track_command.track_options`) or without a sample here fails
`test_every_track_option_is_classified_and_has_a_sample`. The walk runs in-process on a tiny
built sequence (three frames of the dynamic sequence in a dataset folder of its own) and a
three-frame recording of the same frames; the benchmark is never run (its runner is replaced by
a recorder). Where an option's effect is not in the output (--weights and --m0 of a policy, the
bag-reading options, --labeller, the benchmark's options) a spy that calls through records the
value reaching the function that does the work.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from sequence_bag import write_sequence_bag

from planner.cell.protective_stop import StopModel
from planner.cli import main as cli
from planner.cli import track_command
from planner.io import benchmark_scenes as dynamic_benchmark
from planner.io import dataset_paths, datasets, mocap_benchmark, scene_inputs
from planner.io.ros import replay
from planner.io.synth import kinect_simulator as synth
from planner.io.synth import synth_spec
from planner.tracking import live_tracker as tracker
from planner.tracking import policies, sequence_tracking

FRAMES = (0, 1, 2)  # of the built dynamic sequence
OWN_STARTS = [22]  # the tiny sequence's; --starts 3 is told from them
WEIGHTS = "0.1,0.2,0.6,0.1"
WEIGHTS_ARRAY = [0.1, 0.2, 0.6, 0.1]
SELECTORS = ("bag", "policy", "live", "benchmark")  # giving one of these changes the mode


def track_parser() -> argparse.ArgumentParser:
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices["track"]


@functools.cache
def track_actions() -> dict[str, argparse.Action]:
    """dest → action of every `dnbv track` option (help aside)."""
    return {a.dest: a for a in track_parser()._actions if a.dest != "help"}


@pytest.fixture(scope="module")
def world(built_datasets, tmp_path_factory):
    """The tiny built sequence ('tiny' in its own dataset folder: frames 0-2 of the dynamic
    sequence, keyframes a = 0 and b = 2, starts [22]), a recording of the same frames (depth
    images, /tf_static, /joint_states), a cell spec and a calibration for the bag options."""
    root = tmp_path_factory.mktemp("track-options")
    dataset = root / "datasets"
    (dataset / "specs").mkdir(parents=True)
    spec = dataset / "specs" / "tiny.toml"
    shutil.copy(built_datasets.spec_path("dynamic"), spec)  # a sequence spec; the build below is its record
    built = built_datasets.generated_dir() / "dynamic"
    index = json.loads((built / "sequence.json").read_text())
    folder = dataset / "generated" / "tiny"
    folder.mkdir(parents=True)
    (folder / "sequence.json").write_text(
        json.dumps(
            {
                "schema": index["schema"],
                "name": "tiny",
                "rate_hz": 30.0,
                "frames": [str(built / index["frames"][k]) for k in FRAMES],
                "keyframes": {"a": 0, "b": 2},
                "starts": OWN_STARTS,
            }
        )
    )
    manifest = {"schema": "dnbv-build/1", "kind": "sequence", "name": "tiny"}
    manifest |= {"spec_sha256": synth_spec.spec_digest(spec), "generator": synth.generator_id()}
    (folder / "build.json").write_text(json.dumps(manifest))
    assert dataset_paths.status("tiny", dataset) == "built"

    dynamic = built_datasets.load_sequence("dynamic")
    scenes = {k: dynamic.frame(k) for k in FRAMES}
    bag = write_sequence_bag(root / "cell", "sqlite3", scenes, "depth", FRAMES)
    first = scenes[FRAMES[0]]
    calibration = root / "calibration.json"
    calibration.write_text(json.dumps({s.name: s.transform_sensor_to_world.tolist() for s in first.sensors}))
    topics = ",".join(f"{s.name}=/{s.name}/depth/image_raw:/{s.name}/depth/camera_info" for s in first.sensors)
    return SimpleNamespace(
        root=root,
        dataset=dataset,
        bag=bag,
        cell=first.source,
        calibration=calibration,
        topics=topics,
        n_frames=len(FRAMES),
    )


# ---------------------------------------------------------------- how each mode is asked for


def mode_argv(mode: str, world) -> list[str]:
    """The options that make ``mode`` (besides those under test)."""
    source = ["--bag", str(world.bag), "--world-frame", "world"] if mode.endswith("--bag") else []
    run = mode.partition(" ")[0]
    if mode == "benchmark mocap":
        return ["--benchmark", "mocap"]
    return {
        "tracking": source,
        "policy": ["--policy", "hysteresis", *source],
        "live": ["--policy", "paper", "--live", *source],
        "benchmark": ["--benchmark"],
    }[run]


def sample(dest: str, world, out: Path) -> list[str]:
    """A valid value for every option (the default where the default is what is tested: --rate 30
    is still an option given). KeyError: a new option without a sample."""
    return {
        "sequence": ["--sequence", "tiny"],
        "dataset_dir": ["--dataset-dir", str(world.dataset)],
        "mode": ["--mode", "full"],
        "starts": ["--starts", "3"],
        "weights": ["--weights", WEIGHTS],
        "m0": ["--m0", "4"],
        "json": ["--json"],
        "decisions": ["--decisions", str(out / "decisions.jsonl")],
        "trajectory": ["--trajectory", str(out / "arm.csv")],
        "trajectory_bag": ["--trajectory-bag", str(out / "arm_bag")],
        "bag": ["--bag", str(world.bag)],
        "benchmark": ["--benchmark"],
        "seeds": ["--seeds", "1,3"],
        "benchmark_dir": ["--benchmark-dir", str(out / "benchmark")],
        "mocap": ["--mocap", str(out / "mocap")],
        "duration": ["--duration", "2"],
        "history": ["--history", "12"],
        "stop": ["--stop", "on"],
        "policy": ["--policy", "hysteresis"],
        "live": ["--live"],
        "world_frame": ["--world-frame", "world"],
        "topics": ["--topics", world.topics],
        "rate": ["--rate", "30"],
        "tolerance": ["--tolerance", "0.01"],
        "calibration": ["--calibration", str(world.calibration)],
        "base_frame": ["--base-frame", "base_link"],
        "cell": ["--cell", str(world.cell)],
        "joints_topic": ["--joints-topic", "/joint_states"],
        "labeller": ["--labeller", "projective"],
    }[dest]


def run_track(capsys, argv: list[str]) -> SimpleNamespace:
    try:
        code = cli.main(["track", *argv])
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    captured = capsys.readouterr()
    return SimpleNamespace(code=code, out=captured.out, err=captured.err)


def assert_refused(result, *expected: str) -> None:
    lines = result.err.strip().splitlines()
    assert result.code == 2 and "Traceback" not in result.err, result.err
    assert len(lines) == 1 and lines[0].startswith("dnbv: error: "), result.err
    for text in expected:
        assert text in lines[0], (text, lines[0])


@pytest.fixture
def no_work(monkeypatch):
    """Every entry point of a track's work raises: a refusal must come before any of them."""

    def work(*args, **kwargs):
        raise AssertionError("the work began before the options were checked")

    for module, name in (
        (scene_inputs, "load_sequence_frames"),
        (datasets, "load_sequence"),
        (replay, "open_bag"),
        (dynamic_benchmark, "run_benchmark"),
        (mocap_benchmark, "run_mocap_benchmark"),
    ):
        monkeypatch.setattr(module, name, work)


# ---------------------------------------------------------------- the table is complete


def test_every_track_option_is_classified_and_has_a_sample(world, tmp_path):
    actions = track_actions()
    options = track_command.track_options()
    assert set(actions) == set(options), "classify every option in planner.cli.track_command.track_options"
    for dest in actions:
        assert set(options[dest]) <= set(track_command.TRACK_MODES), dest
        assert sample(dest, world, tmp_path)[0] in actions[dest].option_strings  # a sample for each
    for (dest, value), (modes, _) in track_command.TRACK_CHOICES.items():
        assert value in actions[dest].choices and set(modes) <= set(options[dest])
    # each mode is what its options make it
    for mode in track_command.TRACK_MODES:
        args = cli.build_parser().parse_args(["track", *mode_argv(mode, world)])
        assert track_command.track_mode(args) == mode


# ---------------------------------------------------------------- what a mode does not use: one line


def test_an_option_a_mode_does_not_use_is_refused_in_one_line_before_any_work(world, tmp_path, capsys, no_work):
    options = track_command.track_options()
    for mode, label in track_command.TRACK_MODES.items():
        unused = [d for d in track_actions() if mode not in options[d] and d not in SELECTORS]
        assert unused, mode  # (a selector makes another mode: the modes' own walks)
        for dest in unused:
            result = run_track(capsys, [*mode_argv(mode, world), *sample(dest, world, tmp_path)])
            assert_refused(result, f"dnbv: error: {track_actions()[dest].option_strings[-1]}: not used by {label}")
        # the selectors the benchmark cannot take (--live without a policy: the next test)
        if mode == "benchmark":
            for flag in (["--bag", str(world.bag)], ["--live"]):
                assert_refused(run_track(capsys, ["--benchmark", *flag]), f"{flag[0]}: not used by --benchmark")
    for (dest, value), (modes, why) in track_command.TRACK_CHOICES.items():
        for mode, label in track_command.TRACK_MODES.items():
            if mode not in modes:
                flag = track_actions()[dest].option_strings[-1]
                result = run_track(capsys, [*mode_argv(mode, world), flag, value])
                assert_refused(result, f"{flag} {value}: not used by {label}", why)
    assert not list(tmp_path.iterdir()), "a refused run wrote something"


def test_values_a_live_run_or_a_policy_run_cannot_take_are_refused_before_any_work(world, tmp_path, capsys, no_work):
    for source in ([], ["--bag", str(world.bag), "--world-frame", "world"]):
        for policy in ("oracle", "all", None):
            argv = [*source, "--live", *(["--policy", policy] if policy else [])]
            assert_refused(
                run_track(capsys, argv), f"--live: --policy expected one of {', '.join(tracker.LIVE_POLICIES)}"
            )
        for option in ("trajectory", "trajectory_bag"):
            flag = sample(option, world, tmp_path)
            assert_refused(run_track(capsys, [*source, "--policy", "all", *flag]), f"{flag[0]} with --policy all")
    # --dataset-dir names where a sequence *name* is looked up: with a sequence folder it does nothing
    folder = world.dataset / "generated" / "tiny"
    result = run_track(capsys, ["--sequence", str(folder), "--dataset-dir", str(world.dataset)])
    assert_refused(result, "--dataset-dir: not used with --sequence", "a sequence folder")
    assert not list(tmp_path.iterdir())


def test_output_paths_are_checked_before_any_work_in_every_mode_that_writes(world, tmp_path, capsys, no_work):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a bag")
    not_a_bag = tmp_path / "not-a-bag"
    not_a_bag.mkdir()
    for mode in track_command.track_options()["decisions"]:
        base = mode_argv(mode, world)
        for argv, expected in (
            (["--decisions", str(tmp_path)], "--decisions"),
            (["--trajectory", str(tmp_path / "no" / "arm.csv")], "--trajectory"),
            (["--trajectory-bag", str(a_file)], "--trajectory-bag"),
            (["--trajectory-bag", str(not_a_bag)], "--trajectory-bag"),
            (["--trajectory-bag", str(tmp_path / "no" / "bag")], "--trajectory-bag"),
        ):
            assert_refused(run_track(capsys, [*base, *argv]), f"dnbv: error: {expected} ")
    assert a_file.read_text() == "not a bag" and not list(not_a_bag.iterdir())


# ---------------------------------------------------------------- what a mode uses: it takes effect


@pytest.fixture
def spies(monkeypatch):
    """name → the arguments of every call (by parameter name) of the functions that do a track's
    work, each still doing it; the benchmark's runner only records (it takes minutes)."""
    calls: dict[str, list[dict]] = {}

    def spy(module, name, passthrough=True, nothing=()):
        original = getattr(module, name)
        signature = inspect.signature(original)

        def recorded(*args, **kwargs):
            calls.setdefault(name, []).append(signature.bind(*args, **kwargs).arguments)
            return original(*args, **kwargs) if passthrough else (list(nothing) or [])

        monkeypatch.setattr(module, name, recorded)

    spy(scene_inputs, "load_sequence_frames")
    spy(datasets, "load_sequence")
    spy(replay, "open_bag")
    spy(sequence_tracking, "track_frames")
    spy(policies, "run_policy")
    spy(dynamic_benchmark, "run_benchmark", passthrough=False)
    spy(mocap_benchmark, "run_mocap_benchmark", passthrough=False, nothing=([], []))
    original_init = tracker.LiveTracker.__init__
    live_signature = inspect.signature(original_init)

    def live_init(self, *args, **kwargs):
        calls.setdefault("LiveTracker", []).append(live_signature.bind(self, *args, **kwargs).arguments)
        original_init(self, *args, **kwargs)

    monkeypatch.setattr(tracker.LiveTracker, "__init__", live_init)
    return calls


def benchmark_runner(mode: str) -> str:
    """The function a benchmark mode's work goes through."""
    return "run_mocap_benchmark" if mode == "benchmark mocap" else "run_benchmark"


def settings_of(mode: str, calls) -> list:
    """The PolicySettings the mode's work got."""
    run = mode.partition(" ")[0]
    key = {"policy": "run_policy", "live": "LiveTracker", "benchmark": benchmark_runner(mode)}[run]
    return [c["settings"] for c in calls[key]]


def check_effect(dest: str, mode: str, world, out: Path, result, calls, labeller: str) -> None:
    """Assert that option ``dest`` (given as `sample`; --labeller as ``labeller``) did what it
    says in ``mode``."""
    data = json.loads(result.out)  # --json: checked below; the others read the JSON
    run = mode.partition(" ")[0]
    from_bag = mode.endswith("--bag")
    if dest == "json":
        assert isinstance(data, dict)
    elif dest in ("sequence", "dataset_dir"):
        assert data["sequence"] == "tiny"
        loads = calls.get("load_sequence_frames", []) + calls.get("load_sequence", [])
        assert loads and all(c["name"] == "tiny" and Path(c["dataset_dir"]) == world.dataset for c in loads)
    elif dest == "bag":
        assert data["sequence"] == Path(world.bag).name and calls["open_bag"][0]["bag"] == str(world.bag)
    elif dest == "mode":  # --mode full: every frame
        if run == "tracking":
            assert data["frames"] == world.n_frames
        elif run == "benchmark":
            assert calls[benchmark_runner(mode)]  # the benchmark runs every frame of its sequences
        else:
            assert all(r["frames"] == world.n_frames for r in data["runs"])
        if "load_sequence_frames" in calls:
            assert all(c["mode"] == "full" for c in calls["load_sequence_frames"])
    elif dest == "starts":
        rows = data["tracks"] if run == "tracking" else data["runs"]
        assert [r["start"] for r in rows] == [3]
    elif dest == "weights":
        if run == "tracking":
            assert np.allclose(list(data["weights"].values()), WEIGHTS_ARRAY)
        else:
            assert all(np.allclose(s.weights.as_array(), WEIGHTS_ARRAY) for s in settings_of(mode, calls))
    elif dest == "m0":
        if run == "tracking":
            assert data["m0"] == 4
        else:
            assert all(s.m0 == 4 for s in settings_of(mode, calls))
    elif dest == "decisions":
        records = [json.loads(line) for line in (out / "decisions.jsonl").read_text().splitlines()]
        if run == "tracking":
            assert len(records) == sum(len(t["frames"]) for t in data["tracks"])
        else:  # one per (policy, start, frame) of the moving arm
            assert [(r["policy"], r["start"], r["frame"]) for r in records] == [
                (row["policy"], row["start"], k) for row in data["runs"] for k in range(world.n_frames)
            ]
            moves = sum(row["moves"] for row in data["runs"])
            assert sum(r["reason"] not in ("stay", "in transit") for r in records) == moves
        assert all(len(r["joints"]) == 6 and r["stamp"] == r["frame"] / 30.0 for r in records)
    elif dest == "trajectory":
        table = np.loadtxt(out / "arm.csv", delimiter=",", skiprows=2)
        assert table.ndim == 2 and table.shape[1] == 13
    elif dest == "trajectory_bag":
        assert (out / "arm_bag" / "metadata.yaml").is_file()
    elif dest == "seeds":
        assert list(calls["run_benchmark"][0]["seeds"]) == [1, 3]
    elif dest == "benchmark_dir":
        assert Path(calls[benchmark_runner(mode)][0]["folder"]) == out / "benchmark"
    elif dest == "mocap":
        assert calls["run_mocap_benchmark"][0]["mocap_dir"] == str(out / "mocap")
    elif dest == "history":
        assert all(s.history_s == 12.0 for s in settings_of(mode, calls))
    elif dest == "stop":
        assert all(isinstance(s.stop, StopModel) for s in settings_of(mode, calls))
    elif dest == "duration":
        assert calls["run_mocap_benchmark"][0]["duration_s"] == 2.0
    elif dest == "policy":
        if run == "benchmark":
            assert tuple(calls[benchmark_runner(mode)][0]["policies"]) == ("hysteresis",)
        else:
            assert {r["policy"] for r in data["runs"]} == {"hysteresis" if run == "policy" else "paper"}
    elif dest == "live":
        assert "timing" in data and calls["LiveTracker"] and "run_policy" not in calls
    elif dest == "labeller":
        for c in calls.get("load_sequence_frames", []):
            assert c["labeller"] == labeller
    elif dest in BAG_PARAMETERS:  # the bag-reading options reach the bag's reader
        assert from_bag
        parameter, value = BAG_PARAMETERS[dest]
        assert calls["open_bag"][0][parameter] == value(world), dest
    elif dest == "benchmark":  # what the recorder ran
        if mode == "benchmark mocap":
            assert calls["run_mocap_benchmark"] and "run_benchmark" not in calls
            (settings,) = settings_of(mode, calls)
            assert data == {
                "benchmark": "mocap",
                "n_sequences": 0,
                "history_s": settings.history_s,  # 30 s unless --history is given too
                "sequences": [],
                "runs": [],
                "summary": [],
            }
        else:  # the bare --benchmark: the random benchmark, as before
            assert calls["run_benchmark"] and data == {"runs": [], "summary": []}
    else:  # pragma: no cover - a new option without a check
        raise AssertionError(f"no effect check for {dest}: add one")


BAG_PARAMETERS = {
    "world_frame": ("world_frame", lambda w: "world"),
    "topics": ("topics", lambda w: w.topics),
    "rate": ("rate_hz", lambda w: 30.0),
    "tolerance": ("tolerance_s", lambda w: 0.01),
    "calibration": ("calibration", lambda w: str(w.calibration)),
    "base_frame": ("base_frame", lambda w: "base_link"),
    "cell": ("cell", lambda w: str(w.cell)),
    "joints_topic": ("joints_topic", lambda w: "/joint_states"),
}

RUNS = [
    ("tracking", "keyframes", "raycast"),
    ("tracking", "full", "projective"),
    ("tracking --bag", "full", "projective"),
    ("policy", "full", "raycast"),
    ("policy --bag", "full", "projective"),
    ("live", "full", "projective"),
    ("live --bag", "full", "projective"),
    ("benchmark", "full", "projective"),
    ("benchmark mocap", "full", "projective"),
]


@pytest.mark.parametrize("mode, frames, labeller", RUNS)
def test_every_option_a_mode_uses_takes_effect(world, tmp_path, capsys, spies, mode, frames, labeller):
    """One run per mode with every option it uses given: each one's effect checked (a --mode and
    --labeller value each, over the runs: `RUNS`)."""
    options = track_command.track_options()
    used = [dest for dest in track_actions() if mode in options[dest]]
    argv = list(mode_argv(mode, world))
    for dest in used:
        if dest in ("mode", "labeller"):
            argv += [f"--{dest}", {"mode": frames, "labeller": labeller}[dest]]
        elif sample(dest, world, tmp_path)[0] not in argv:  # (what makes the mode is given already)
            argv += sample(dest, world, tmp_path)
    result = run_track(capsys, argv)
    assert result.code == 0, result.err
    assert "Traceback" not in result.err
    for dest in used:
        if dest == "mode" and frames == "keyframes":
            data = json.loads(result.out)
            assert data["mode"] == "keyframes" and data["frames"] == 2  # keyframes a, b
            assert [t["frames"] for t in data["tracks"]] == [[0, 2]]
        else:
            check_effect(dest, mode, world, tmp_path, result, spies, labeller)


def test_a_policy_or_live_run_without_mode_runs_every_frame(world, tmp_path, capsys, spies):
    """--mode defaults to keyframes for the paper's tracking only: --policy P used to run the arm
    'in real time' through the five keyframes as if they were consecutive frames."""
    base = ["--sequence", "tiny", "--dataset-dir", str(world.dataset), "--json", "--starts", "3"]
    result = run_track(capsys, [*base, "--policy", "paper"])
    assert result.code == 0, result.err
    assert json.loads(result.out)["runs"][0]["frames"] == world.n_frames
    assert [c["mode"] for c in spies["load_sequence_frames"]] == ["full"]
    result = run_track(capsys, base)
    assert result.code == 0 and json.loads(result.out)["mode"] == "keyframes"


def test_the_issue_command_writes_the_policy_decisions(world, tmp_path, capsys):
    """`dnbv track --policy P --mode full --decisions FILE` (the issue): one record per frame of
    the moving arm, agreeing with the run's metrics and its trajectory."""
    out = tmp_path / "decisions.jsonl"
    argv = ["--sequence", "tiny", "--dataset-dir", str(world.dataset), "--policy", "paper", "--mode", "full"]
    result = run_track(capsys, [*argv, "--starts", "3", "--decisions", str(out), "--json"])
    assert result.code == 0, result.err
    (row,) = json.loads(result.out)["runs"]
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(records) == row["frames"] == world.n_frames
    assert sum(r["occluded"] for r in records) == row["occluded_frames"]
    assert sum(r["held"] is None for r in records) == row["transit_frames"]
    assert records[0]["held"] == 3 and all(r["policy"] == "paper" and r["start"] == 3 for r in records)
    moved = [r for r in records if r["held"] is not None and r["view"] != r["held"]]
    assert len(moved) == row["moves"]
    for r in records:
        assert r["reason"] in ("stay", "held view occluded", "better view", "in transit")
        assert (r["reason"] == "in transit") == (r["held"] is None)
