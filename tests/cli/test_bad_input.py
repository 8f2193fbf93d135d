"""The bad-input corpus: every bad spec, cloud, CLI argument, label file, sequence,
output path and failed write is one line on stderr, exit 2, no traceback, naming the culprit; valid
edge inputs exit 0. Cases run in-process through `planner.cli.main.main` (fast); only the failed writes
(RLIMIT_FSIZE, which needs its own process) and the interrupted build run as subprocesses."""

from __future__ import annotations

import copy
import errno
import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from planner.base import checked_files as files
from planner.base.checked_files import ply_bytes
from planner.base.errors import InputError
from planner.cli import main as cli

REPO = Path(__file__).resolve().parents[2]
DNBV = [sys.executable, "-m", "planner.cli"]
T = "2024-01-01T00:00:00Z"


# ---------------------------------------------------------------- running dnbv


def run(capsys, *argv) -> tuple[int, str, str]:
    capsys.readouterr()
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    out, err = capsys.readouterr()
    return code, out, err


PROGRESS = re.compile(r"^.+ \[[#-]+\] +\d+\.\d%")  # planner.base.progress's bar, a line per 10 % off a terminal


def assert_one_line_error(result, *culprits: str) -> str:
    """Exit 2 and one error line on stderr (besides progress bar lines) naming every culprit."""
    code, _, err = result
    assert "Traceback" not in err, err
    lines = [line for line in err.strip().splitlines() if not PROGRESS.match(line)]
    assert code == 2 and len(lines) == 1, f"exit {code}, stderr {err!r}"
    assert lines[0].startswith("dnbv: error: "), lines[0]
    for culprit in culprits:
        assert culprit in lines[0], f"{culprit!r} not in {lines[0]!r}"
    return lines[0]


# ---------------------------------------------------------------- a small scene on disk


@pytest.fixture(scope="module")
def cell(tmp_path_factory, scene):
    """The demo scene at a quarter resolution written as a spec folder; (folder, spec dict with
    absolute cloud paths)."""
    from planner.cell.scene_spec import write_scene

    folder = tmp_path_factory.mktemp("cell")
    write_scene(scene, folder)
    spec = json.loads((folder / "scene.json").read_text())
    spec.pop("notes", None)
    for entry in spec["clouds"]:
        entry["file"] = str(folder / entry["file"])
    return folder, spec


def spec_file(tmp_path, spec, name="s.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(spec))
    return path


def edited(spec, edit):
    out = copy.deepcopy(spec)
    edit(out)
    return out


def put(path: str, value):
    """An edit setting the field at dotted ``path`` ("dome.radius", "sensors.0.width")."""

    def edit(spec):
        keys = path.split(".")
        table = spec
        for key in keys[:-1]:
            table = table[int(key)] if isinstance(table, list) else table.setdefault(key, {})
        last = keys[-1]
        if isinstance(table, list):
            table[int(last)] = value
        elif value is DELETE:
            del table[last]
        else:
            table[last] = value

    return edit


class _Delete:
    """The field deleted (its repr names it, so the test ids are the same in every process)."""

    def __repr__(self) -> str:
        return "<deleted>"


DELETE = _Delete()
EYE = np.eye(4).tolist()
SKEW = [[1.0, 0.5, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]

SPEC_CASES = [
    ("schema", "dnbv-scene/9", "field 'schema'"),
    ("schema", DELETE, "missing field 'schema'"),
    ("name", "", "field 'name'"),
    ("name", 7, "field 'name'"),
    ("target", [0.25, 0.05], "field 'target'"),
    ("target", [0.25, "x", 0.03], "field 'target'"),
    ("target", [5.0, 5.0, 5.0], "field 'target'"),
    ("target", [1e300, 0.0, 0.0], "field 'target'"),
    ("table_normal", [0.0, 0.0, 0.0], "field 'table_normal'"),
    ("table_normal", [0, 0, 1, 0], "field 'table_normal'"),
    ("table_centre", [0.0, 0.0], "field 'table_centre'"),
    ("table_centre", [0.0, 0.0, float("inf")], "field 'table_centre'"),
    ("dome.radius", -1.0, "field 'dome.radius'"),
    ("dome.radius", 0, "field 'dome.radius'"),
    ("dome.radius", 100.0, "field 'dome.radius'"),
    ("dome.radius", 1e300, "field 'dome.radius'"),
    ("dome.radius", "0.7", "field 'dome.radius'"),
    ("dome.radius", True, "field 'dome.radius'"),
    ("dome.theta_lim_deg", 1.0, "field 'dome.theta_lim_deg'"),
    ("dome.theta_lim_deg", 0, "field 'dome.theta_lim_deg'"),
    ("dome.theta_lim_deg", 91, "field 'dome.theta_lim_deg'"),
    ("dome.subdivisions", 9, "field 'dome.subdivisions'"),
    ("dome.subdivisions", -1, "field 'dome.subdivisions'"),
    ("dome.subdivisions", 2.5, "field 'dome.subdivisions'"),
    ("dome.subdivisions", 10**30, "field 'dome.subdivisions'"),
    ("dome.colour", "red", "unknown field 'dome.colour'"),
    ("dome.origin_height", 1e200, "field 'dome.origin_height'"),
    ("voxel_size", 0, "field 'voxel_size'"),
    ("voxel_size", -0.01, "field 'voxel_size'"),
    ("voxel_size", 2.0, "field 'voxel_size'"),
    ("voxel_size", 0.5, "field 'voxel_size'"),
    ("voxel_size", 1e-300, "field 'voxel_size'"),
    ("workcell.min", [0.9, 0.9, 0.9], "field 'workcell'"),
    ("workcell.max", [0.8, 0.6], "field 'workcell.max'"),
    ("workcell", DELETE, "missing field 'workcell'"),
    ("colour", "red", "unknown field 'colour'"),
    ("sensors", {"name": "k"}, "field 'sensors'"),
    ("sensors.0.pose", [[1, 0], [0, 1]], "field 'sensors[0].pose'"),
    ("sensors.0.pose", SKEW, "sensors[0].pose"),
    ("sensors.0.width", 0, "field 'sensors[0].width'"),
    ("sensors.0.fx", float("inf"), "field 'sensors[0].fx'"),
    ("clouds", [], "field 'clouds'"),
    ("clouds.0.frame", "moon", "field 'clouds[0].frame'"),
    ("clouds.0.sensor", "nobody", "field 'clouds[0].sensor'"),
    ("clouds.0.file", "/nonexistent/cloud.ply", "/nonexistent/cloud.ply"),
    ("clouds.0.file", "/nonexistent/cloud.obj", "cloud.obj"),
    ("occlude", [0], "field 'occlude'"),
    ("occlude", ["1"], "field 'occlude'"),
    ("occlude", [45], "occluded view 45"),
    ("occlude", [10**30], "field 'occlude'"),
    ("clean_clouds", "yes", "field 'clean_clouds'"),
    ("robot.base_pose", "up", "field 'robot.base_pose'"),
    ("robot.base_pose", SKEW, "robot.base_pose"),
    ("robot.arm", "ur5", "unknown field 'robot.arm'"),
]


@pytest.mark.parametrize("field, value, culprit", SPEC_CASES, ids=[f"{c[0]}={c[1]!r}"[:40] for c in SPEC_CASES])
def test_bad_spec_field(capsys, tmp_path, cell, field, value, culprit):
    path = spec_file(tmp_path, edited(cell[1], put(field, value)))
    assert_one_line_error(run(capsys, "plan", path, "--start", "1"), culprit)


def test_sideways_table_normal_names_the_fields_and_why(capsys, tmp_path, cell):
    path = spec_file(tmp_path, edited(cell[1], put("table_normal", [1.0, 0.0, 0.0])))
    line = assert_one_line_error(run(capsys, "plan", path, "--start", "1"), str(path), "no view is reachable")
    assert "'table_normal'" in line and "'dome.radius'" in line and "'robot.base_pose'" in line


NESTED = 100_000
SPEC_FILE_CASES = [
    ("s.json", "[" * NESTED + "]" * NESTED, "nested too deeply"),
    ("s.json", '{"a": ' * NESTED + "1" + "}" * NESTED, "nested too deeply"),
    ("s.toml", "a = " + "[" * NESTED + "]" * NESTED, "nested too deeply"),
    ("s.json", '{"schema": ', "not a valid JSON"),
    ("s.toml", "schema = = 1", "not a valid TOML"),
    ("s.json", "[1, 2, 3]", "expected a table/object"),
    ("s.json", "1e999999", "expected a table/object"),
    ("s.json", b"\xff\xfe{}", "not a valid JSON"),
]


@pytest.mark.parametrize("name, text, culprit", SPEC_FILE_CASES, ids=[f"{c[0]}:{c[2]}" for c in SPEC_FILE_CASES])
def test_bad_spec_file(capsys, tmp_path, name, text, culprit):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    assert_one_line_error(run(capsys, "plan", path, "--start", "1"), str(path), culprit)


def test_spec_path_problems(capsys, tmp_path):
    assert_one_line_error(run(capsys, "plan", tmp_path / "none.json", "--start", "1"), "none.json", "not found")
    assert_one_line_error(run(capsys, "plan", tmp_path, "--start", "1"), str(tmp_path))


# ---------------------------------------------------------------- clouds


def _ply_ascii(points, claimed=None) -> bytes:
    n = len(points) if claimed is None else claimed
    header = (
        f"ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    return (header + "".join(f"{x} {y} {z}\n" for x, y, z in points)).encode()


def _claims(data: bytes, count) -> bytes:
    head, _, body = data.partition(b"end_header\n")
    lines = [
        f"element vertex {count}".encode() if line.startswith(b"element vertex") else line for line in head.split(b"\n")
    ]
    return b"\n".join(lines) + b"end_header\n" + body


def _cloud_bytes(cell) -> bytes:
    return Path(cell[1]["clouds"][0]["file"]).read_bytes()


CLOUD_CASES = {
    "cut half-way": (lambda good: good[: len(good) // 2], "truncated: header says"),
    "cut by a byte": (lambda good: good[:-1], "truncated: header says"),
    "claims 2e9 vertices": (lambda good: _claims(good, 2_000_000_000), "truncated: header says 2000000000 vertices"),
    "claims 1e8 vertices": (lambda good: _claims(good, 100_000_000), "truncated: header says 100000000 vertices"),
    "claims one more": (lambda good: _claims(good, int(good.split(b"element vertex ")[1].split()[0]) + 1), "truncated"),
    "ascii cut": (lambda good: _ply_ascii([[0.1, 0.1, 0.1]] * 3, claimed=10), "header says 10 vertices, file holds 3"),
    "not a ply": (lambda good: b"hello world\n", "not a PLY file"),
    "empty file": (lambda good: b"", "not a PLY file"),
    "no end_header": (lambda good: b"ply\nformat binary_little_endian 1.0\nelement vertex 9\n", "not a PLY file"),
    "bad property type": (lambda good: good.replace(b"property double x", b"property quad x", 1), "not a PLY file"),
    "bad vertex count": (lambda good: _claims(good, "many"), "not a PLY file"),
    "bad format": (lambda good: good.replace(b"binary_little_endian", b"binary_middle_endian", 1), "not a PLY file"),
    "nan points": (lambda good: ply_bytes([[0.1, 0.1, 0.1], [np.nan, 0.0, 0.0]]), "NaN/inf"),
    "zero points": (lambda good: ply_bytes([[0.1, 0.1, 0.1], [0.0, 0.0, 0.0]]), "(0, 0, 0)"),
    "outside the workcell": (lambda good: ply_bytes([[0.1, 0.1, 0.1], [9.0, 0.0, 0.0]]), "outside the workcell"),
}


@pytest.mark.parametrize("case", list(CLOUD_CASES))
def test_bad_cloud(capsys, tmp_path, cell, case):
    make, culprit = CLOUD_CASES[case]
    cloud = tmp_path / "bad.ply"
    cloud.write_bytes(make(_cloud_bytes(cell)))
    path = spec_file(tmp_path, edited(cell[1], put("clouds.0.file", str(cloud))))
    assert_one_line_error(run(capsys, "plan", path, "--start", "1"), "bad.ply", culprit)


@pytest.mark.parametrize("case", ["cut half-way", "claims 2e9 vertices", "ascii cut"])
def test_a_truncated_cloud_is_refused_even_with_clean(capsys, tmp_path, cell, case):
    make, culprit = CLOUD_CASES[case]
    cloud = tmp_path / "bad.ply"
    cloud.write_bytes(make(_cloud_bytes(cell)))
    path = spec_file(tmp_path, edited(cell[1], put("clouds.0.file", str(cloud))))
    started = time.perf_counter()
    assert_one_line_error(run(capsys, "plan", path, "--start", "1", "--clean"), "bad.ply", culprit)
    assert time.perf_counter() - started < 10  # the header's claim is checked before anything is read


def test_a_truncated_depth_image_is_reported(tmp_path):
    from planner.io.datasets import load_depth_images

    (tmp_path / "scene.json").write_text(json.dumps({"notes": {"depth_images": {"k": "depth_k.png"}}}))
    import open3d as o3d

    o3d.io.write_image(str(tmp_path / "depth_k.png"), o3d.geometry.Image(np.full((20, 30), 900, np.uint16)))
    data = (tmp_path / "depth_k.png").read_bytes()
    assert load_depth_images(tmp_path)["k"].shape == (20, 30)
    (tmp_path / "depth_k.png").write_bytes(data[: len(data) - 20])
    with pytest.raises(InputError, match=r"depth_k\.png: truncated"):
        load_depth_images(tmp_path)


# ---------------------------------------------------------------- CLI arguments


ARG_CASES = [
    (["--m0", "0"], "--m0"),
    (["--m0", "-1"], "--m0"),
    (["--m0", "abc"], "--m0"),
    (["--m0", "1.5"], "--m0"),
    (["--m0", str(10**30)], "--m0"),
    (["--m0", str(2**63)], "--m0"),
    (["--m0="], "--m0"),
    (["--start", "0"], "--start 0"),
    (["--start", "999"], "--start 999"),
    (["--start", "19.0"], "--start"),
    (["--start", str(-(10**30))], "--start"),
    (["--weights="], "--weights"),
    (["--weights", "  "], "--weights"),
    (["--weights", "1,2"], "--weights"),
    (["--weights", "a,b,c,d"], "--weights"),
    (["--weights", "0.5,0.5,0.5,-0.5"], "w_jt"),
    (["--weights", "nan,0,0,1"], "w_nocc"),
    (["--weights", "inf,0,0,1"], "w_nocc"),
    (["--weights", "1e308,1e308,0,0"], "--weights"),
    (["--weights", "0.3,0.3,0.3,0.3"], "= 1, got 1.2"),
    (["--occlude="], "--occlude"),
    (["--occlude", ","], "--occlude"),
    (["--occlude", "0"], "--occlude 0"),
    (["--occlude", "a"], "--occlude"),
    (["--occlude", "1,99999999999999999999999"], "--occlude 99999999999999999999999"),
    (["--labeller", "magic"], "--labeller"),
    (["--bogus"], "--bogus"),
]


@pytest.mark.parametrize("extra, culprit", ARG_CASES, ids=[" ".join(c[0])[:40] for c in ARG_CASES])
def test_bad_plan_argument(capsys, tmp_path, cell, extra, culprit):
    path = spec_file(tmp_path, cell[1])
    argv = ["plan", path] + (extra if "--start" in " ".join(extra) else ["--start", "1"] + extra)
    assert_one_line_error(run(capsys, *argv), culprit)


OTHER_ARG_CASES = [
    (["plan", "dynamic", "--start", "1"], "dynamic is a sequence: use dnbv track"),
    (["plan", "nosuchscene", "--start", "1"], "nosuchscene"),
    (["plan", "", "--start", "1"], "scene: expected a value"),
    (["track", "--sequence", "scene1"], "scene1 is a scene: use dnbv plan"),
    (["track", "--sequence", "nosuchsequence"], "nosuchsequence"),
    (["track", "--m0", "0"], "--m0"),
    (["track", "--m0", str(10**20)], "--m0"),
    (["track", "--starts="], "--starts"),
    (["track", "--starts", "x"], "--starts"),
    (["track", "--weights="], "--weights"),
    (["evaluate", "--scenes="], "--scenes"),
    (["evaluate", "--scenes", ","], "--scenes"),
    (["evaluate", "--alphas", "1,2", "--fit"], "--alphas"),
    (["evaluate", "--alphas=", "--fit"], "--alphas"),
    (["evaluate", "--weights", "0.25,0.25,0.25,0.25", "--fit"], "--fit"),
    (["train", "--alphas", "0,1,2"], "α"),
    (["train", "--m0", "-3"], "--m0"),
    (["datasets", "build", "--workers", "0"], "--workers"),
    (["datasets", "build", "--workers", str(10**40)], "--workers"),
    (["datasets", "list", "--dir="], "--dir"),
    (["import-bag", "/nonexistent.bag", "/tmp/dnbv-never-written", "--world-frame", "world"], "/nonexistent.bag"),
]


@pytest.mark.parametrize("argv, culprit", OTHER_ARG_CASES, ids=[" ".join(c[0])[:40] for c in OTHER_ARG_CASES])
def test_bad_other_argument(capsys, built_datasets, argv, culprit):
    assert_one_line_error(run(capsys, *argv), culprit)


def test_datasets_folder_without_specs(capsys, tmp_path):
    assert_one_line_error(run(capsys, "datasets", "list", "--dir", tmp_path), str(tmp_path), "no scene or sequence")


# ---------------------------------------------------------------- label files


def label_doc(labels=None, **top):
    doc = {
        "schema": "dnbv-labels/1",
        "labeller": "ann",
        "kind": "person",
        "rule": None,
        "created": T,
        "labels": [{"scene": "scene1", "start": 1, "next": 2, "by": "ann", "time": T}] if labels is None else labels,
    }
    doc.update(top)
    return doc


def entry(**fields):
    out = {"scene": "scene1", "start": 1, "next": 2, "by": "ann", "time": T}
    out.update(fields)
    return {k: v for k, v in out.items() if v is not DELETE}


LABEL_CASES = [
    ("nested", "[" * NESTED + "]" * NESTED, "nested too deeply"),
    ("nested object", '{"labels": ' * NESTED + "1" + "}" * NESTED, "nested too deeply"),
    ("not json", "{", "not valid JSON"),
    ("a list", [], "expected a JSON object"),
    ("schema", label_doc(schema="dnbv-labels/0"), "field 'schema'"),
    ("missing field", {k: v for k, v in label_doc().items() if k != "kind"}, "missing field 'kind'"),
    ("unknown field", label_doc(extra=1), "unknown field 'extra'"),
    ("kind", label_doc(kind="robot"), "field 'kind'"),
    ("created", label_doc(created="yesterday"), "field 'created'"),
    ("labels not a list", label_doc(labels={"a": 1}), "field 'labels'"),
    ("empty list", label_doc(labels=[]), "the list is empty"),
    ("start 0", label_doc(labels=[entry(start=0)]), "labels[0]: field 'start'"),
    ("start string", label_doc(labels=[entry(start="1")]), "labels[0]: field 'start'"),
    ("next float", label_doc(labels=[entry(next=2.0)]), "labels[0]: field 'next'"),
    ("next bool", label_doc(labels=[entry(next=True)]), "labels[0]: field 'next'"),
    ("no scene", label_doc(labels=[entry(scene=DELETE)]), "missing field 'scene'"),
    ("bad time", label_doc(labels=[entry(time="noon")]), "field 'time'"),
    ("duplicate", label_doc(labels=[entry(), entry()]), "duplicate label"),
    ("contradiction", label_doc(labels=[entry(), entry(next=3)]), "contradicts"),
]


@pytest.mark.parametrize("case, data, culprit", LABEL_CASES, ids=[c[0] for c in LABEL_CASES])
def test_bad_label_file(capsys, tmp_path, case, data, culprit):
    bad, good = tmp_path / "bad.json", tmp_path / "good.json"
    bad.write_text(data if isinstance(data, str) else json.dumps(data))
    good.write_text(json.dumps(label_doc()))
    assert_one_line_error(run(capsys, "evaluate", "--labels", bad, "--against", good), "bad.json", culprit)
    assert_one_line_error(run(capsys, "evaluate", "--labels", good, "--against", bad), "bad.json", culprit)


def test_label_file_paths(capsys, tmp_path):
    good = tmp_path / "good.json"
    good.write_text(json.dumps(label_doc()))
    assert_one_line_error(run(capsys, "evaluate", "--labels", tmp_path / "no.json", "--against", good), "no.json")
    assert_one_line_error(run(capsys, "evaluate", "--labels", tmp_path, "--against", good), str(tmp_path))


# ---------------------------------------------------------------- sequences


SEQUENCE_CASES = [
    ("nested", "[" * NESTED + "]" * NESTED, "nested too deeply"),
    ("not json", "{", "not a valid sequence file"),
    ("schema", {"schema": "nope"}, "field 'schema'"),
]


@pytest.mark.parametrize("case, data, culprit", SEQUENCE_CASES, ids=[c[0] for c in SEQUENCE_CASES])
def test_bad_sequence_folder(capsys, tmp_path, case, data, culprit):
    folder = tmp_path / "seq"
    folder.mkdir()
    (folder / "sequence.json").write_text(data if isinstance(data, str) else json.dumps(data))
    assert_one_line_error(run(capsys, "track", "--sequence", folder), "sequence.json", culprit)


def test_sequence_folder_problems(capsys, tmp_path):
    (tmp_path / "gap" / "frame_0000").mkdir(parents=True)
    (tmp_path / "gap" / "frame_0002").mkdir()
    assert_one_line_error(run(capsys, "track", "--sequence", tmp_path / "gap"), "gap")
    (tmp_path / "empty").mkdir()
    assert_one_line_error(run(capsys, "track", "--sequence", tmp_path / "empty"), "empty")


# ---------------------------------------------------------------- output places (checked before writing)


@pytest.fixture
def quick_demo(monkeypatch, scene):
    """`dnbv demo-scene` with the quarter-resolution demo scene (the full one takes seconds)."""
    import planner.io.synth.kinect_simulator

    monkeypatch.setattr(planner.io.synth.kinect_simulator, "demo_scene", lambda *a, **k: scene)


def test_demo_scene_output_places(capsys, tmp_path, quick_demo):
    afile = tmp_path / "afile"
    afile.write_text("keep")
    assert_one_line_error(run(capsys, "demo-scene", afile), "afile", "not a folder")
    assert afile.read_text() == "keep"
    assert_one_line_error(run(capsys, "demo-scene", afile / "sub"), "afile", "not a folder")
    blocked = tmp_path / "blocked"
    (blocked / "scene.json").mkdir(parents=True)
    assert_one_line_error(run(capsys, "demo-scene", blocked), "scene.json", "is a folder")
    assert sorted(p.name for p in blocked.iterdir()) == ["scene.json"]  # nothing written before the check
    code, out, err = run(capsys, "demo-scene", tmp_path / "ok")
    assert code == 0 and out.strip().endswith("scene.json") and not err


def test_report_output_places(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep")
    assert_one_line_error(run(capsys, "report", afile, "--scenes", "demo"), "afile", "not a folder")
    folder = tmp_path / "rep"
    (folder / "results.json").mkdir(parents=True)
    (folder / "report.md").write_text("the old report")
    assert_one_line_error(run(capsys, "report", folder, "--scenes", "demo"), "results.json", "is a folder")
    assert (folder / "report.md").read_text() == "the old report"
    (folder / "results.json").rmdir()
    (folder / "figures").write_text("not a folder")
    assert_one_line_error(run(capsys, "report", folder, "--scenes", "demo"), "figures", "not a folder")
    assert_one_line_error(run(capsys, "evaluate", "--scenes", "demo", "--report", afile), "afile", "not a folder")


def test_label_rule_output_places(capsys, tmp_path):
    assert_one_line_error(run(capsys, "label", "rule", "--output", tmp_path), "--output", "is a folder")
    afile = tmp_path / "afile"
    afile.write_text("keep")
    assert_one_line_error(run(capsys, "label", "rule", "--output", afile / "rule.json"), "afile", "not a folder")
    assert afile.read_text() == "keep"


def test_track_output_places(capsys, tmp_path):
    assert_one_line_error(run(capsys, "track", "--decisions", tmp_path), "--decisions", "folder")
    assert_one_line_error(run(capsys, "track", "--trajectory", tmp_path / "no" / "t.csv"), "--trajectory", "not found")


# ---------------------------------------------------------------- failed writes


def _enospc(monkeypatch, after: int = 0):
    """os.write in planner.base.checked_files fails with ENOSPC after ``after`` calls (a full disk)."""
    real, calls = os.write, [0]

    def write(fd, data):
        calls[0] += 1
        if calls[0] > after:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(files.os, "write", write)


def test_a_full_disk_keeps_the_old_demo_scene(capsys, tmp_path, quick_demo, monkeypatch):
    folder = tmp_path / "demo"
    assert run(capsys, "demo-scene", folder)[0] == 0
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    _enospc(monkeypatch, after=1)  # the first cloud is written, the second fails
    line = assert_one_line_error(
        run(capsys, "demo-scene", folder), "write failed", "[Errno 28] No space left on device"
    )
    assert str(folder / "cloud_kinect_2.ply") in line
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # no torn file, no temporary left


def test_a_full_disk_keeps_the_old_label_file(tmp_path, monkeypatch):
    from planner.learning import labels

    path = tmp_path / "person-ann.json"
    labels.add_label(path, "scene1", 1, 2, "ann")
    before = path.read_bytes()
    _enospc(monkeypatch)
    with pytest.raises(files.WriteError, match=r"person-ann\.json: write failed: \[Errno 28\]"):
        labels.add_label(path, "scene1", 3, 4, "ann")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["person-ann.json"]  # and no lock file left


def test_a_failed_read_back_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "c.ply"
    files.write_atomic(path, ply_bytes(np.ones((5, 3))))
    before = path.read_bytes()
    with pytest.raises(files.WriteError, match=r"c\.ply: write failed: read back: truncated: header says 6 vertices"):
        files.write_atomic(path, _claims(ply_bytes(np.ones((5, 3))), 6))
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["c.ply"]


def _limited(limit: int):
    def preexec():  # the child's file-size limit; SIGXFSZ is dnbv's to ignore (planner.base.checked_files)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def dnbv_limited(limit: int, *argv, cwd=REPO):
    return subprocess.run(
        DNBV + [str(a) for a in argv], capture_output=True, text=True, cwd=cwd, preexec_fn=_limited(limit), timeout=300
    )


def assert_subprocess_error(result, *culprits):
    return assert_one_line_error((result.returncode, result.stdout, result.stderr), *culprits)


QUICK_DEMO = (
    "import sys, planner.io.synth.kinect_simulator as s; full = s.demo_scene; s.demo_scene = lambda: full(stride=4); "
    "from planner.cli.main import main; raise SystemExit(main(sys.argv[1:]))"
)


def test_a_file_size_limit_keeps_the_old_demo_scene(capsys, tmp_path, quick_demo):
    folder = tmp_path / "demo"
    assert run(capsys, "demo-scene", folder)[0] == 0
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    result = subprocess.run(
        [sys.executable, "-c", QUICK_DEMO, "demo-scene", str(folder)],
        capture_output=True,
        text=True,
        cwd=REPO,
        preexec_fn=_limited(20_000),
        timeout=300,
    )
    assert_subprocess_error(result, str(folder / "cloud_kinect_1.ply"), "write failed: [Errno 27] File too large")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # no torn file, no temporary left


def test_a_file_size_limit_keeps_the_old_dataset(tmp_path):
    from specs import small_spec

    from planner.io import dataset_build, dataset_paths, datasets

    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "one.toml").write_text(small_spec("one"))
    dataset_build.build_all(tmp_path, workers=1)
    one = tmp_path / "generated" / "one"
    before = {p.name: p.read_bytes() for p in one.iterdir()}
    for workers in ("1", "2"):  # in-process and in the worker processes
        result = dnbv_limited(4_000, "datasets", "build", "--force", "--dir", tmp_path, "--workers", workers)
        line = assert_subprocess_error(result, "write failed: [Errno 27] File too large", str(one))
        assert ".tmp-" not in line  # the file the build was making, not its temporary copy
        assert {p.name: p.read_bytes() for p in one.iterdir()} == before
        assert dataset_paths.status("one", tmp_path) == "built"
        assert not [p for p in (tmp_path / "generated").iterdir() if p.name.startswith((".tmp-", ".old-"))]
    assert datasets.load_dataset_scene("one", tmp_path).name == "one"


def test_a_file_size_limit_keeps_the_old_rule_labels(tmp_path):
    code = (
        "import sys; from planner.learning import labels; from planner.base import checked_files as files; "
        "files.ignore_file_size_signal(); "
        "f = labels.read_labels(sys.argv[1]); "
        "many = tuple(labels.Label('s%d' % k, 1, 2, 'x', f.created) for k in range(2000)); "
        "labels.write_labels(sys.argv[1], labels.LabelFile(f.labeller, f.kind, f.rule, f.created, many))"
    )
    path = tmp_path / "rule.json"
    path.write_text(json.dumps(label_doc()))
    before = path.read_bytes()
    result = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=REPO, preexec_fn=_limited(20_000)
    )
    assert result.returncode == 1 and "rule.json: write failed: [Errno 27] File too large" in result.stderr
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["rule.json"]


# ---------------------------------------------------------------- stale temporaries and interrupted builds


def test_stale_label_temporaries_are_removed_by_the_next_write(tmp_path):
    from planner.learning import labels

    path = tmp_path / "person-ann.json"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".person-ann.json.{dead.pid}-0badf00d.tmp"
    mine = tmp_path / f".person-ann.json.{os.getpid()}-0badf00d.tmp"  # a live writer's: kept
    old = tmp_path / ".person-ann.json.abcd_123.tmp"  # from before temporaries named their owner
    for p in (stale, mine, old):
        p.write_text("half a file")
    os.utime(old, (time.time() - 2 * files.LEGACY_AGE,) * 2)
    labels.add_label(path, "scene1", 1, 2, "ann")
    assert not stale.exists() and not old.exists() and mine.exists()


def test_an_interrupted_build_is_cleaned_up_by_the_next(tmp_path):
    from specs import small_spec

    from planner.io import dataset_build, dataset_paths, datasets

    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "one.toml").write_text(small_spec("one"))
    generated = tmp_path / "generated"
    build = subprocess.Popen(
        DNBV + ["datasets", "build", "--dir", str(tmp_path), "--workers", "1"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while not (generated.is_dir() and any(p.name.startswith(".tmp-") for p in generated.iterdir())):
        assert build.poll() is None and time.monotonic() < deadline, "the build ended before it could be killed"
        time.sleep(0.02)
    os.kill(build.pid, signal.SIGKILL)
    build.wait()
    assert [p.name for p in generated.iterdir() if p.name.startswith(".tmp-")]  # what a kill -9 leaves
    assert dataset_paths.status("one", tmp_path) != "built"
    dataset_build.build_all(tmp_path, workers=1)
    assert dataset_paths.status("one", tmp_path) == "built"
    assert not [p.name for p in generated.iterdir() if p.name.startswith((".tmp-", ".old-"))]
    assert datasets.load_dataset_scene("one", tmp_path).name == "one"


# ---------------------------------------------------------------- valid edge inputs: exit 0


VALID_CASES = [
    (lambda s: s, ["--m0", "1"]),
    (lambda s: s, ["--m0", str(2**63 - 1)]),
    (lambda s: s, ["--weights", "1,0,0,0"]),
    (lambda s: s, ["--weights", "0.0805,0.238,0.585,0.096"]),
    (lambda s: s, ["--occlude", "1,2,44", "--json"]),
    (put("dome.theta_lim_deg", 90), []),
    (put("dome.theta_lim_deg", 9.92), []),
    (put("dome.subdivisions", 0), []),
    (put("voxel_size", 0.05), []),
]


@pytest.mark.parametrize("edit, extra", VALID_CASES, ids=[f"valid{k}" for k in range(len(VALID_CASES))])
def test_valid_edge_inputs(capsys, tmp_path, cell, edit, extra):
    path = spec_file(tmp_path, edited(cell[1], edit))
    code, out, err = run(capsys, "plan", path, "--start", "1", *extra)
    assert code == 0 and "Traceback" not in err and out, err


def test_valid_edge_clouds(capsys, tmp_path, cell):
    good = np.asarray([[0.1, 0.1, 0.1], [0.2, 0.1, 0.1], [0.1, 0.3, 0.2]])
    for name, data in (
        ("ascii.ply", _ply_ascii(good)),
        ("f4.ply", ply_bytes(good)),
        ("f8.ply", ply_bytes(good, "<f8")),
    ):
        (tmp_path / name).write_bytes(data)
        path = spec_file(tmp_path, edited(cell[1], put("clouds.0.file", str(tmp_path / name))))
        code, out, err = run(capsys, "plan", path, "--start", "1")
        assert code == 0 and out, err
    (tmp_path / "zeros.ply").write_bytes(ply_bytes(np.vstack([good, np.zeros((2, 3))])))
    path = spec_file(tmp_path, edited(cell[1], put("clouds.0.file", str(tmp_path / "zeros.ply"))))
    assert run(capsys, "plan", path, "--start", "1", "--clean")[0] == 0


def test_a_valid_label_agreement(capsys, tmp_path):
    good = tmp_path / "good.json"
    good.write_text(json.dumps(label_doc()))
    code, out, err = run(capsys, "evaluate", "--labels", good, "--against", good)
    assert code == 0 and "100" in out, err


# ---------------------------------------------------------------- the public API: InputError and nothing else

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=6),
    st.lists(st.integers(-3, 50), max_size=3),
    st.tuples(st.floats(allow_nan=True)),
    st.builds(object),
    st.just(np.array([1.0, 2.0])),
    st.just(np.int64(3)),
)
HASHABLE = st.one_of(
    st.none(), st.booleans(), st.floats(allow_nan=True), st.integers(-(2**70), 2**70), st.text(max_size=4)
)
API = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))


def only_input_errors(call, *args, **kwargs):
    try:
        return call(*args, **kwargs)
    except InputError as error:
        assert "\n" not in str(error), str(error)
        return None


@API
@given(start=JUNK, m0=JUNK, occlude=JUNK)
def test_next_view_raises_only_input_errors(base_frame, start, m0, occlude):
    from planner.core.decision import next_view

    only_input_errors(next_view, base_frame, start, m0=m0, occlude=occlude)


@API
@given(frame=JUNK, weights=JUNK)
def test_next_view_checks_the_frame_and_weights(base_frame, frame, weights):
    from planner.core.decision import next_view

    only_input_errors(next_view, frame, 0)
    only_input_errors(next_view, base_frame, 0, weights)


def test_next_view_messages_match_the_cli(base_frame):
    from planner.core.decision import next_view

    for kwargs, message in (
        ({"start": 19.0}, "start: expected an integer view index"),
        ({"start": 0, "m0": float("nan")}, "m0: expected an integer ≥ 1, got nan"),
        ({"start": 0, "m0": 10**30}, "m0: expected an integer in 1..9223372036854775807"),
        ({"start": 0, "occlude": (1.5,)}, "occluded: expected an integer view index"),
        ({"start": 0, "occlude": (99,)}, "occluded view 100: expected an index in 1..44"),
        ({"start": 99}, "start view 100: expected an index in 1..44"),
    ):
        with pytest.raises(InputError, match=re.escape(message)):
            next_view(base_frame, **kwargs)


@API
@given(values=st.lists(JUNK, max_size=5), four=st.tuples(JUNK, JUNK, JUNK, JUNK))
def test_weights_raise_only_input_errors(values, four):
    from planner.core.objective import Weights

    only_input_errors(lambda: Weights.from_array(values).validated())
    only_input_errors(lambda: Weights(*four).validated())


@API
@given(
    target=JUNK,
    normal=JUNK,
    radius=JUNK,
    theta_lim=JUNK,
    subdivisions=JUNK.filter(lambda v: not (isinstance(v, int) and 5 < v < 8)),  # valid but slow
)
def test_build_dome_raises_only_input_errors(target, normal, radius, theta_lim, subdivisions):
    from planner.core.dome import build_dome

    only_input_errors(build_dome, target, normal, radius, theta_lim, subdivisions)
    only_input_errors(build_dome, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.7, theta_lim, 2)


@API
@given(theta=JUNK, occluders=JUNK, m0=JUNK, sigma=JUNK, lim=JUNK, candidates=JUNK)
def test_score_raises_only_input_errors(base_frame, theta, occluders, m0, sigma, lim, candidates):
    from planner.core.objective import Weights, score

    n = base_frame.dome.n_views
    good = {
        "theta": base_frame.dome.theta,
        "theta_lim": base_frame.dome.theta_lim,
        "occluders": base_frame.occluders,
        "m0": 3,
        "angle_from_current": base_frame.geodesic[0],
        "joint_distance_from_current": np.zeros(n),
        "sigma_jt": 1.0,
        "candidates": np.ones(n, bool),
        "weights": Weights.paper(),
    }
    for key, value in (
        ("theta", theta),
        ("occluders", occluders),
        ("m0", m0),
        ("sigma_jt", sigma),
        ("theta_lim", lim),
        ("candidates", candidates),
        ("weights", theta),
    ):
        only_input_errors(score, **{**good, key: value})


SPEC_KEYS = [
    "schema",
    "name",
    "target",
    "table_normal",
    "table_centre",
    "dome",
    "workcell",
    "voxel_size",
    "sensors",
    "occlude",
    "robot",
]


@API
@given(spec=st.one_of(JUNK, st.dictionaries(st.sampled_from(SPEC_KEYS), JUNK, max_size=6)), path=JUNK)
def test_scene_loading_raises_only_input_errors(cell, spec, path):
    from planner.cell.scene_spec import load_scene, scene_from_spec

    only_input_errors(scene_from_spec, spec, clouds=())
    if isinstance(spec, dict):
        only_input_errors(scene_from_spec, {**cell[1], **spec}, clouds=())
    only_input_errors(load_scene, path)


@API
@given(scene=JUNK, labeller=JUNK)
def test_prepare_frame_raises_only_input_errors(scene, labeller):
    from planner.perception.frame_preparation import prepare_frame

    only_input_errors(prepare_frame, scene, labeller)


@API
@given(labeller=st.one_of(JUNK, st.text(max_size=70)), scene=JUNK, start=JUNK, next_=JUNK)
def test_labels_raise_only_input_errors(tmp_path_factory, labeller, scene, start, next_):
    from planner.learning import labels

    checked = only_input_errors(labels.validate_labeller, labeller)
    assert checked is None or re.fullmatch(r"[A-Za-z0-9_-]{1,64}", checked)
    only_input_errors(labels.add_label, tmp_path_factory.mktemp("labels") / "l.json", scene, start, next_, labeller)


def test_a_labeller_id_with_a_trailing_newline_is_refused():
    from planner.learning import labels

    with pytest.raises(InputError, match="labeller 'ann\\\\n'"):
        labels.validate_labeller("ann\n")


@API
@given(labels_=st.one_of(JUNK, st.dictionaries(st.tuples(st.text(max_size=3), HASHABLE), JUNK, max_size=3)), m0=JUNK)
def test_evaluate_raises_only_input_errors(base_frame, labels_, m0):
    from planner.learning import evaluation

    only_input_errors(evaluation.evaluate, [base_frame], labels_, m0=3)
    only_input_errors(evaluation.evaluate, [base_frame], None, m0=m0)
