"""The Viser app server-side: every GUI callback driven by setting its handle's value (Viser
fires on_update synchronously when a value is set on the server), checked against direct
planner calls. One app for the module (a server on a free port, no browser): the built-in demo
scene, the demo written to disk and read back, a dataset folder whose only spec is broken, and
a four-frame stand-in sequence made from the demo scene."""

from __future__ import annotations

import base64
import math
import re
import subprocess
import sys
import threading
import time
import urllib.request
from dataclasses import dataclass, field, replace
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zstandard

from dnbv_viz import layers, sources
from dnbv_viz.app import Studio, embed_html, is_loopback
from planner.errors import InputError
from planner.objective import Weights
from planner.scene import load_scene, write_scene
from planner.tracking import next_view

try:
    import planner.labels as labels_api
except ImportError:  # pragma: no cover - until planner.labels exists
    labels_api = None
needs_labels = pytest.mark.skipif(labels_api is None, reason="planner.labels is needed for the labelling tests")


@dataclass
class StandInSequence:
    """Duck-typed planner.datasets.Sequence: the demo scene with its arm cloud moved per frame."""

    name: str
    scenes: list
    starts: tuple
    rate_hz: float = 30.0
    keyframes: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.scenes)

    def frame(self, k: int):
        return self.scenes[k]


def moved_arm(scene, dx: float):
    """The scene with every point above 0.2 m (the arm) shifted by dx in x."""
    clouds = []
    for cloud in scene.clouds:
        points = cloud.points_in_world.copy()
        arm = points[:, 2] > 0.2
        points[arm, 0] += dx
        clouds.append(replace(cloud, points_in_world=points))
    return replace(scene, clouds=tuple(clouds))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    (root / "specs").mkdir()
    (root / "specs" / "broken.toml").write_text("schema = [unclosed\n")  # listed by list_scenes, fails to load
    return root


@pytest.fixture(scope="module")
def studio(dataset, tmp_path_factory):
    demo = sources._load_demo()
    disk = tmp_path_factory.mktemp("disk-demo")
    write_scene(demo, disk)
    starts = tuple(int(v) + 1 for v in (0, 4, 10))
    sequence = StandInSequence("stand-in", [moved_arm(demo, dx) for dx in (0.0, 0.15, 0.3, 0.45)], starts,
                               keyframes={"a": 0, "b": 1, "c": 2, "d": 3})
    extra = {"disk-demo": lambda progress=None: load_scene(disk / "scene.json"),
             "stand-in": ("sequence", lambda progress=None: sequence)}
    app = Studio(dataset_dir=dataset, port=0, catalog=sources.Catalog(dataset, extra=extra),
                 exports_dir=tmp_path_factory.mktemp("exports"), animate=False, preload=False)
    app.launch(wait=True, scene="demo")
    yield app
    app.stop()


@pytest.fixture
def demo(studio):
    """The demo scene shown, start 1, the paper's weights and m0, labelling off."""
    if studio.scene_name != "demo":
        assert studio.select_scene("demo")
    studio.panels.labelling.mode.value = False
    studio.reset_to_paper()
    studio.set_start(0)
    return studio


def wait_for(predicate, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def planner_decision(studio, weights=None, m0=None, start=None):
    w = np.asarray(studio.weights_raw if weights is None else weights, dtype=float)
    return next_view(studio.frame, studio.start if start is None else start, Weights.from_array(w / w.sum()),
                     studio.m0 if m0 is None else m0)


# ---------------------------------------------------------------- weights, m0, start → replan


def test_weight_sliders_replan_as_the_planner(demo):
    sliders = demo.panels.weights.sliders
    decisions = set()
    for name, value in [("nocc", 0.9), ("vis", 0.9), ("dist", 0.9), ("jt", 0.9), ("dist", 0.05), ("nocc", 0.0)]:
        sliders[name].value = value
        raw = demo.weights_raw
        assert raw[["nocc", "vis", "dist", "jt"].index(name)] == pytest.approx(value)
        assert raw.sum() == pytest.approx(1.0)  # "keep Σw = 1" rescales the other three
        expected = planner_decision(demo, raw)
        assert demo.decision.next == expected.next
        assert np.allclose(demo.decision.terms.p_total, expected.terms.p_total)
        decisions.add(demo.decision.next)
    assert len(decisions) > 1, "the settings above must move the planned view"
    # the sliders show the weights in use (rounded to their step)
    shown = [sliders[n].value for n in ("nocc", "vis", "dist", "jt")]
    assert np.allclose(shown, demo.weights_raw, atol=5e-4)


def test_free_sliders_plan_with_normalised_weights_and_normalise_button(demo):
    w = demo.panels.weights
    w.keep_sum.value = False
    try:
        for name, value in zip(("nocc", "vis", "dist", "jt"), (0.4, 0.4, 0.4, 0.4)):
            w.sliders[name].value = value
        assert demo.weights_raw.sum() == pytest.approx(1.6)
        assert np.allclose(demo.decision.weights.as_array(), 0.25)
        assert "Σ = 1.600" in w.used.content
        w.normalise.value = True  # the button
        assert np.allclose(demo.weights_raw, 0.25)
        for name in ("nocc", "vis", "dist", "jt"):
            w.sliders[name].value = 0.0
        assert demo.decision is None and "sum to 0" in demo.plan_error
        assert "sum to 0" in w.used.content
    finally:
        w.keep_sum.value = True
        demo.reset_to_paper()
    assert demo.decision is not None and np.allclose(demo.weights_raw, Weights.paper().as_array())


def test_m0_slider_recolours_the_dome_as_fig6(demo):
    kin = demo.frame.kinematics

    def check():
        occluded = demo.decision.occluded
        for i, facet in enumerate(demo.dome.facets):
            expected = layers.UNREACHABLE if not kin.reachable[i] else layers.OCCLUDED if occluded[i] else layers.FREE
            assert tuple(facet.color) == expected, f"view {i + 1}"

    check()
    before = int(demo.decision.occluded.sum())
    demo.panels.weights.m0.value = 60 if demo.panels.weights.m0.max >= 60 else demo.panels.weights.m0.max
    m0 = demo.m0
    assert demo.decision.m0 == m0
    assert np.array_equal(demo.decision.occluded, demo.decision.occluders >= m0)
    assert int(demo.decision.occluded.sum()) < before
    check()
    demo.panels.weights.m0.value = 1
    assert int(demo.decision.occluded.sum()) >= before
    check()


def test_colour_modes(demo):
    demo.panels.scene.colour.value = "p_total"
    p = demo.decision.terms.p_total
    best = int(np.argmax(p))
    assert tuple(demo.dome.facets[best].color) == tuple(layers.ramp(np.array([1.0]), 0, 1)[0])
    demo.panels.scene.colour.value = "state"
    assert tuple(demo.dome.facets[demo.decision.start].color) in (layers.FREE, layers.OCCLUDED)


def test_start_view_dropdown_buttons_and_robot_pose(demo):
    frame = demo.frame
    reachable = [int(v) for v in np.flatnonzero(frame.kinematics.reachable)]
    assert demo.panels.scene.start.options == tuple(str(v + 1) for v in reachable)
    target = reachable[7]
    demo.panels.scene.start.value = str(target + 1)
    assert demo.start == target and demo.decision.start == target
    assert demo.decision.next == planner_decision(demo).next
    # the arm is posed at the start view's IK configuration, and yourdfpy's chain agrees with Pinocchio
    q = frame.kinematics.joints[target]
    assert np.array_equal(demo.robot.q, q)
    urdf = demo.robot.urdf._urdf
    tool_in_base = urdf.get_transform("tool0", urdf.scene.graph.base_frame if urdf.scene else "world",
                                      collision_geometry=demo.robot.meshes == "light")
    tool_in_world = frame.scene.mount.transform_base_to_world @ tool_in_base
    camera = demo.prepared.camera_poses[target]  # planner.robot.UR10.camera_pose(q); camera = tool0 in the demo
    assert np.allclose(tool_in_world, camera, atol=1e-6)
    assert np.allclose(camera[:3, 3], frame.dome.positions_in_world[target], atol=1e-5)
    # the current view's frustum sits at that pose; the planned one at the next view (or hidden: stay)
    frustum = demo.dome.nodes["current"]
    assert np.allclose(frustum.position, camera[:3, 3])
    planned = demo.dome.nodes["planned"]
    if demo.decision.next != target:
        assert planned.visible and np.allclose(planned.position, demo.prepared.camera_poses[demo.decision.next][:3, 3])
    else:
        assert not planned.visible
    # previous / next / go to planned
    group = demo.panels.scene.start_step
    group.value = "next ▶"
    assert demo.start == reachable[8]
    group.value = "◀ previous"
    assert demo.start == target
    planned_view = demo.decision.next
    group.value = "go to planned"
    assert demo.start == planned_view
    # an unreachable view cannot be a start
    unreachable = int(np.flatnonzero(~frame.kinematics.reachable)[0])
    assert not demo.set_start(unreachable)
    assert demo.start == planned_view
    assert "unreachable" in demo.log[-1][1]


def test_move_arrow_follows_the_plan(demo):
    demo.panels.weights.sliders["nocc"].value = 0.9  # moves off the occluded views
    body, head = demo.dome.nodes.get("planner_move_body"), demo.dome.nodes.get("planner_move_head")
    d, dome = demo.decision, demo.frame.dome
    if d.next == d.start:
        assert body is None or not body.visible
        return
    assert body.visible and head.visible
    tip = head.points[0][1]
    direction = (tip - dome.target_in_world) / np.linalg.norm(tip - dome.target_in_world)
    assert np.degrees(math.acos(np.clip(direction @ dome.directions[d.next], -1, 1))) < 1.0
    assert tuple(head.colors) == layers.PLANNED


def test_facet_click_inspects_with_the_planner_terms(demo):
    view = 12
    facet = demo.dome.facets[view]
    callback = facet._impl.click_cb[0].callback  # what Viser calls for a click on this facet

    class Event:
        client = None

    callback(Event())
    assert demo.selected == view
    text = demo.panels.inspect.details.content
    terms = demo.decision.terms
    assert f"**view {view + 1}**" in text
    assert f"| m_i (occluders) | {int(demo.decision.occluders[view])}" in text
    assert f"{math.degrees(demo.frame.dome.theta[view]):.1f}°" in text
    assert f"**{terms.p_total[view]:.4f}**" in text
    assert f"| P_dist | {terms.p_dist[view]:.4f} |" in text
    jd = demo.frame.kinematics.joint_distance_from(demo.start)[view]
    assert f"{jd:.3f} rad" in text
    # the P_total plot holds the same numbers
    data = demo.panels.inspect.plot.data
    assert np.allclose(data[0], np.arange(1, demo.frame.dome.n_views + 1))
    assert np.allclose(data[1], terms.p_total)
    assert np.allclose(data[4], demo.decision.weights.dist * terms.p_dist)
    # "make this the start view"
    demo.panels.inspect.make_start.value = True
    assert demo.start == view
    # the camera preview of the selected view is rendered by the worker
    assert wait_for(lambda: demo.preview_view == view)
    image = demo.preview_image
    assert image.shape == (212, 256, 3) and (image != 255).any(axis=2).mean() > 0.2


def test_prescribed_score_in_the_plot_follows_alpha(demo):
    training = sources.training_module()
    if training is None:
        pytest.skip("planner.training not available")
    demo.panels.weights.alphas[0].value = 2.0
    column = np.asarray(training.prescribed_score(demo.frame, demo.alphas, demo.m0))[:, demo.start]
    assert np.allclose(demo.panels.inspect.plot.data[-1], np.nan_to_num(column))  # NaN (unreachable) drawn as 0


def test_voxel_layers(demo):
    demo.panels.scene.voxels.value = "seen"
    demo.panels.scene.occluders.value = True
    try:
        seen = demo.voxels.nodes["seen"]
        occluders = demo.voxels.nodes["occluders"]
        # the occluders drawn are the voxels the planner counted onto the dome
        assert len(occluders.points) == int(demo.frame.occluders.sum())
        assert len(seen.points) > len(occluders.points)
    finally:
        demo.panels.scene.voxels.value = "off"
        demo.panels.scene.occluders.value = False
    assert not demo.voxels.nodes


# ---------------------------------------------------------------- scenes


def test_scene_switching_and_a_broken_scene(demo):
    assert "broken" in demo.catalog.names  # listed by planner.datasets.list_scenes, fails to load
    dropdown = demo.panels.scene.scene
    dropdown.value = "broken"
    assert demo.scene_name == "demo" and dropdown.value == "demo"  # reverted, the shown scene kept
    level, text = demo.log[-1]
    assert level == "error" and "broken" in text
    assert "broken" in demo.panels.scene.status.content
    dropdown.value = "disk-demo"  # the other scenes stay usable
    assert demo.scene_name == "disk-demo" and demo.frame.scene.name == "demo"
    assert demo.decision.next == planner_decision(demo).next
    names = demo.catalog.names
    demo.panels.scene.scene_step.value = "next ▶"
    assert demo.scene_name == names[(names.index("disk-demo") + 1) % len(names)] or demo.scene_name == "disk-demo"
    assert demo.select_scene("demo")


# ---------------------------------------------------------------- labelling


@pytest.fixture
def labeller(demo, dataset):
    path = dataset / "labels" / "person-tester.json"
    path.unlink(missing_ok=True)
    demo.undo_stack.clear()
    demo.panels.labelling.labeller.value = ""
    demo.panels.labelling.labeller.value = "tester"
    demo.panels.labelling.mode.value = True
    yield path
    demo.panels.labelling.mode.value = False


def click(studio, view0):
    class Event:
        client = None

    studio.dome.facets[view0]._impl.click_cb[0].callback(Event())


@needs_labels
def test_label_click_saves_advances_and_undoes(demo, labeller):
    assert demo.label_path == labeller
    start = demo.start
    click(demo, 20)
    saved = labels_api.read_labels(labeller)  # saved at once, through planner.labels
    assert saved.kind == "person" and saved.labeller == "tester"
    assert saved.lookup() == {("demo", start + 1): 21}
    reachable = [int(v) for v in demo.reachable_views()]
    assert demo.start == reachable[reachable.index(start) + 1]  # the next unlabelled start
    assert "1 of 41" in demo.panels.labelling.progress.content
    # the green arrow is this file's label for the start shown
    demo.set_start(start)
    body = demo.dome.nodes["supervisor_move_body"]
    assert body.visible and tuple(np.asarray(body.colors).reshape(-1, 3)[0]) == layers.SUPERVISOR
    # relabel the same start, then undo twice: back to the first label, then to none
    click(demo, 30)
    assert labels_api.read_labels(labeller).lookup()[("demo", start + 1)] == 31
    demo.panels.labelling.undo.value = True
    assert labels_api.read_labels(labeller).lookup()[("demo", start + 1)] == 21
    demo.panels.labelling.undo.value = True
    assert labels_api.read_labels(labeller).lookup() == {}
    assert demo.start == start


@needs_labels
def test_unreachable_and_occluded_views_can_be_labels(demo, labeller):
    """The paper's supervisor chose regardless of joint limits: any facet is a valid label."""
    unreachable = int(np.flatnonzero(~demo.frame.kinematics.reachable)[0])
    start = demo.start
    click(demo, unreachable)
    assert labels_api.read_labels(labeller).lookup()[("demo", start + 1)] == unreachable + 1


@needs_labels
def test_agreement_with_the_planner(demo, labeller):
    starts = [int(v) for v in demo.reachable_views()[:4]]
    planned = {}
    for s in starts:
        demo.set_start(s)
        planned[s] = planner_decision(demo).next
        click(demo, planned[s] if s != starts[0] else (planned[s] + 1) % demo.frame.dome.n_views)
    assert wait_for(lambda: "3 of 4" in demo.agreement_text), demo.agreement_text
    assert demo.agreement() == (3, 4, 3, 4)


@needs_labels
def test_labelling_a_whole_scene_moves_to_the_next_scene(demo, labeller, dataset):
    reachable = [int(v) for v in demo.reachable_views()]
    existing = [labels_api.Label("demo", v + 1, v + 1, "tester", labels_api.utc_now()) for v in reachable[1:]]
    labels_api.write_labels(labeller, labels_api.LabelFile("tester", "person", None, labels_api.utc_now(), tuple(existing)))
    demo.panels.labelling.labeller.value = ""
    demo.panels.labelling.labeller.value = "tester"
    demo.set_start(reachable[0])
    click(demo, 5)
    assert len(labels_api.read_labels(labeller).labels) == len(reachable)
    # every demo start is labelled: on to the next static scene ("broken" is skipped: it failed)
    assert demo.scene_name == "disk-demo"
    assert demo.select_scene("demo")


@needs_labels
def test_two_threads_labelling_at_once_lose_nothing(demo, labeller):
    barrier = threading.Barrier(2)
    errors = []

    def label(view):
        barrier.wait()
        try:
            click(demo, view)
        except Exception as error:  # pragma: no cover - reported below
            errors.append(error)

    threads = [threading.Thread(target=label, args=(v,)) for v in (14, 15)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    saved = labels_api.read_labels(labeller)
    assert sorted(label.next for label in saved.labels) == [15, 16]
    assert len({label.start for label in saved.labels}) == 2


@needs_labels
@pytest.mark.parametrize("name", ["../escape", "a/b", "x" * 65, "bad name", "ünï"])
def test_labeller_names_cannot_escape_the_labels_folder(demo, dataset, name, tmp_path):
    before = sorted(p for p in dataset.parent.rglob("*") if p.is_file())
    demo.panels.labelling.labeller.value = name
    assert demo.label_path is None and demo.labeller == ""
    assert demo.log[-1][0] == "error"
    demo.panels.labelling.mode.value = True
    click(demo, 3)
    after = sorted(p for p in dataset.parent.rglob("*") if p.is_file())
    assert after == before
    demo.panels.labelling.mode.value = False


@needs_labels
def test_a_corrupt_label_file_is_reported_and_kept(demo, dataset):
    path = dataset / "labels" / "person-mallory.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('{"schema": "dnbv-labels/1", "labels": [')
    content = path.read_bytes()
    demo.panels.labelling.labeller.value = "mallory"
    assert demo.label_error and "kept unchanged" in demo.label_error
    assert "mallory" in demo.panels.labelling.status.content
    demo.panels.labelling.mode.value = True
    start = demo.start
    click(demo, 7)
    assert path.read_bytes() == content  # never overwritten
    assert demo.start == start
    demo.panels.labelling.mode.value = False
    # a corrupt ground-truth file is reported too, and the app goes on
    demo.panels.labelling.truth.value = path.name
    assert demo.truth is None and demo.truth_error
    demo.panels.labelling.truth.value = "(none)"
    path.unlink()


# ---------------------------------------------------------------- weights fit


def test_fit_w_from_alpha_uses_planner_training(demo):
    training = sources.training_module()
    if training is None:
        pytest.skip("planner.training not available")
    demo.panels.weights.fit.value = True
    assert wait_for(lambda: demo.fit_result is not None, timeout=60)
    # static scenes other than the demo: disk-demo (broken is skipped with a warning)
    expected = training.fit_weights([demo.cache.get(("disk-demo", 0)).frame], alphas=demo.alphas, m0=demo.m0)
    assert np.allclose(demo.fit_result.weights.as_array(), expected.weights.as_array(), atol=1e-9)
    assert wait_for(lambda: np.allclose(demo.weights_raw, expected.weights.as_array()))
    assert "residual" in demo.panels.weights.fit_result.content
    demo.panels.weights.reset.value = True
    assert np.allclose(demo.weights_raw, Weights.paper().as_array()) and demo.alphas == (0.5, 1.0, 2.0)


# ---------------------------------------------------------------- dynamic sequence


def test_dynamic_sequence_tracking_playback_and_paths(studio):
    assert studio.select_scene("stand-in")
    sequence = studio.sequence
    assert studio.start == sequence.starts[0] - 1 and studio.frame_index == 0
    d = studio.panels.dynamic
    assert d.frame.max == sequence.n_frames - 1 and d.keyframes.visible
    # stepping tracks: the planned view of frame k is the current view of frame k + 1
    planned = studio.decision.next
    studio.advance(1)
    assert studio.frame_index == 1 and studio.start == planned
    d.keyframes.value = "c"
    assert studio.frame_index == 2
    d.frame.value = 3
    assert studio.frame_index == 3 and studio.panels.scene.status.content.startswith("**stand-in · frame 3 of 3**")
    # tracked paths from the three starts: planner.sequence_tracking.track on the same frames
    tracking = sources.sequence_tracking_module()
    if tracking is None:
        pytest.skip("planner.sequence_tracking not available")
    assert wait_for(lambda: len(studio.tracks) == 3, timeout=60)
    frames = [studio.light_frames[k].frame for k in range(sequence.n_frames)]
    for start1 in sequence.starts:
        expected = tracking.track(frames, start1 - 1, studio.weights_used(), studio.m0)
        assert studio.tracks[start1 - 1].path == expected.path
    assert len(studio.dome.path_markers) == 3
    # track from a start, then play and pause
    d.track_from.value = str(sequence.starts[1])
    assert studio.frame_index == 0 and studio.start == sequence.starts[1] - 1
    d.play.value = True
    assert studio.playing
    assert wait_for(lambda: studio.frame_index >= 2, timeout=20)
    d.play.value = True
    assert not studio.playing
    assert np.isfinite(studio.playback_fps)
    assert studio.select_scene("demo")


def test_recording_of_the_playback(studio):
    assert studio.select_scene("stand-in")
    html, viser_file = studio.export_recording("playback")
    recording = decode_viser(viser_file.read_bytes())
    assert recording["durationSeconds"] == pytest.approx(studio.sequence.n_frames / studio.sequence.rate_hz)
    assert b"__VISER_EMBED_DATA__" in html.read_bytes()
    assert studio.select_scene("demo")
    with pytest.raises(InputError, match="dynamic sequence"):
        studio.export_recording("nothing")


# ---------------------------------------------------------------- export


def decode_viser(data: bytes) -> dict:
    """A .viser file: 8-byte size, zstd( 8-byte msgpack length, msgpack, buffers )."""
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    length = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + length])


def test_export_scene_writes_a_self_contained_page(demo):
    demo.panels.export.name.value = "demo-start1"
    demo.panels.export.save.value = True
    html = demo.exports_dir / "demo-start1.html"
    viser_file = demo.exports_dir / "demo-start1.viser"
    assert html.is_file() and viser_file.is_file()
    text = html.read_text()
    assert "<script" in text and "__VISER_EMBED_DATA__" in text
    assert not re.search(r'<script[^>]+src="(?!data:)', text), "the page must not load scripts from elsewhere"
    encoded = re.search(r'__VISER_EMBED_DATA__="([^"]+)"', text).group(1)
    names = {m[1].get("name") for m in decode_viser(base64.b64decode(encoded))["messages"] if isinstance(m[1], dict)}
    assert "/dome/facets/1" in names and "/cloud/kinect_1" in names
    assert {m[1].get("name") for m in decode_viser(viser_file.read_bytes())["messages"]} >= {"/dome/facets/44"}
    assert "saved" in demo.panels.export.result.content


def test_export_opens_on_the_exporting_clients_viewpoint(demo):
    class Camera:
        position = np.array([1.0, -2.0, 1.5])
        look_at = np.array([0.2, 0.1, 0.1])
        up_direction = np.array([0.0, 0.0, 1.0])

    class Client:
        camera = Camera()

        def add_notification(self, *args, **kwargs):
            pass

    before = demo.server.initial_camera.position.copy()
    html, viser_file = demo.export_scene("viewpoint", Client())
    messages = [m[1] for m in decode_viser(viser_file.read_bytes())["messages"]]
    positions = [m.get("position") for m in messages if m.get("type") == "SetCameraPositionMessage"]
    assert positions and np.allclose(positions[-1], Camera.position)
    assert np.allclose(demo.server.initial_camera.position, before)  # restored for "Reset View"


@pytest.mark.parametrize("name", ["../up", "a/b", "", "x" * 65, "dot.html", "/etc/passwd"])
def test_export_names_cannot_escape_the_exports_folder(demo, name):
    before = sorted(demo.exports_dir.parent.rglob("*"))
    demo.panels.export.name.value = name
    demo.panels.export.save.value = True
    assert demo.log[-1][0] == "error" and "export name" in demo.log[-1][1]
    assert sorted(demo.exports_dir.parent.rglob("*")) == before


def test_embed_html_matches_viser_as_html(demo):
    page = embed_html(b"\x00\x01")
    reference = demo.server.get_scene_serializer()
    assert page.startswith(reference.as_html().split("<script>window.__VISER_EMBED_DATA__")[0][:200])
    assert 'window.__VISER_EMBED_DATA__="AAE="' in page


# ---------------------------------------------------------------- drawing helpers


def test_render_points_projects_and_keeps_the_nearest():
    pose = np.eye(4)  # camera at the origin looking along +z
    points = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0], [0.5, 0.0, 1.0]])
    colours = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], dtype=np.uint8)
    image = layers.render_points(points, colours, pose, 101, 101, 100.0, 100.0, splat=1)
    assert tuple(image[50, 50]) == (0, 255, 0)  # the nearer of the two on the axis
    assert tuple(image[50, 100]) == (0, 0, 255)  # x = 0.5 at z = 1 → u = 50 + 50
    assert (image != 255).any(axis=2).sum() == 2
    behind = layers.render_points(np.array([[0.0, 0.0, -1.0]]), colours[:1], pose, 11, 11, 10.0, 10.0)
    assert (behind == 255).all()


def test_arc_and_box_edges():
    a, b = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    points = layers.arc(np.zeros(3), a, b, 2.0, n=5)
    assert np.allclose(points[0], 2 * a) and np.allclose(points[-1], 2 * b)
    assert np.allclose(np.linalg.norm(points, axis=1), 2.0)
    edges = layers.box_edges([0, 0, 0], [1, 2, 3])
    assert edges.shape == (12, 2, 3)
    assert sorted(np.round(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1), 9)) == [1] * 4 + [2] * 4 + [3] * 4


def test_public_share_links_are_refused(studio):
    assert studio.server.request_share_url() is None  # what Viser calls on a client's ShareUrlRequest
    assert studio.log[-1][0] == "warning" and "share" in studio.log[-1][1].lower()


def test_loopback_hosts():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("example.org")


# ---------------------------------------------------------------- dnbv serve


@needs_labels
def test_dnbv_serve_starts_with_a_corrupt_label_file_and_warns_off_loopback(tmp_path):
    dataset = tmp_path / "dataset"
    (dataset / "labels").mkdir(parents=True)
    corrupt = dataset / "labels" / "rule.json"
    corrupt.write_text("{ not json")
    process = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "serve", "--dataset", str(dataset), "--host", "0.0.0.0", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and url is None:
            line = process.stdout.readline()
            match = re.search(r"(http://\S+)", line)
            if match and "DNBV Studio" in line:
                url = match.group(1)
        assert url is not None, "dnbv serve printed no URL"
        with urllib.request.urlopen(url, timeout=30) as response:
            assert response.status == 200 and b"<html" in response.read(2000).lower()
    finally:
        process.terminate()
        try:
            _, stderr = process.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            _, stderr = process.communicate()
    assert "warning: listening on 0.0.0.0" in stderr
    assert "rule.json" in stderr and "kept" in stderr  # reported, not overwritten
    assert corrupt.read_text() == "{ not json"
