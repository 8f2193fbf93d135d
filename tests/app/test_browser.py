"""The app in a real browser: Playwright for Python driving Debian's /usr/bin/chromium (headless,
WebGL through SwiftShader). `playwright install` cannot download browsers here, so the tests use
the system chromium through ``executable_path`` and skip, saying so, when it is missing
(`make test` and .ci/run install it: scripts/browser-deps.sh).

The app runs as `dnbv serve` does: one session per browser tab. The catalogue holds the demo
scene, a renamed copy of it (a second scene to label) and a four-frame stand-in sequence."""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-renderer-backgrounding",
    "--disable-background-timer-throttling",
    "--disable-backgrounding-occluded-windows",
]

if not CHROMIUM.exists():
    pytest.skip(
        f"browser tests skipped: Debian chromium not found at {CHROMIUM} "
        "(install it with `bash scripts/browser-deps.sh`, which `make test` runs)",
        allow_module_level=True,
    )
sync_api = pytest.importorskip(
    "playwright.sync_api",
    reason="browser tests skipped: the playwright package is not installed (pip install -e '.[test]')",
)

from frames import stand_in_sequence  # noqa: E402

import planner.learning.labels as labels_api  # noqa: E402
from dnbv_viz import sources  # noqa: E402
from dnbv_viz.app import Studio  # noqa: E402
from dnbv_viz.state import Display  # noqa: E402
from planner.cell.scene_spec import load_scene, write_scene  # noqa: E402
from planner.core.decision import next_view  # noqa: E402
from planner.core.objective import Weights  # noqa: E402


def wait_for(predicate, timeout=30.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("browser-dataset")


@pytest.fixture(scope="module")
def studio(dataset, tmp_path_factory):
    demo = sources._load_demo()
    disk = tmp_path_factory.mktemp("copy")
    write_scene(replace(demo, name="copy"), disk)
    sequence = stand_in_sequence(demo)
    extra = {
        "copy": lambda progress=None: load_scene(disk / "scene.json"),
        "stand-in": ("sequence", lambda progress=None: sequence),
    }
    # SwiftShader renders on the CPU: keep the frames cheap.
    app = Studio(
        dataset_dir=dataset,
        port=0,
        catalog=sources.Catalog(dataset, extra=extra),
        preload=True,
        display=Display(animate=False, max_points=20_000),
    )
    app.launch(wait=False, scene="demo")
    yield app
    app.stop()


@pytest.fixture(scope="module")
def browser():
    profile = tempfile.mkdtemp(prefix="dnbv-chromium-")  # a fresh --user-data-dir
    with sync_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, args=FLAGS, viewport={"width": 960, "height": 700}
        )
        try:
            yield context
        finally:
            context.close()
    shutil.rmtree(profile, ignore_errors=True)


def open_page(browser, studio):
    """A new tab on the app; returns (page, its ClientHandle, its Session)."""
    known = set(studio.server.get_clients())
    page = browser.new_page()
    page.goto(studio.url)
    wait_for(lambda: set(studio.server.get_clients()) - known, what="the page's websocket client")
    client_id = (set(studio.server.get_clients()) - known).pop()
    page.wait_for_selector("canvas", timeout=30_000)
    wait_for(lambda: client_id in studio.sessions, what="the page's session")
    session = studio.session_of(client_id)
    wait_for(lambda: session.state.shown.decision is not None, timeout=60, what="the first scene in the session")
    wait_for(lambda: "44 views" in page.inner_text("body"), what="the GUI panel")
    return page, studio.server.get_clients()[client_id], session


@pytest.fixture(scope="module")
def main_page(browser, studio):
    """One tab kept open for the module's tests (loading the app costs seconds in SwiftShader)."""
    page, client, session = open_page(browser, studio)
    yield page, client, session
    page.close()


def gui_input(page, label: str, kind: str) -> sync_api.Locator:
    """The input of the GUI row labelled ``label`` (kind: NumberInput, TextInput, Checkbox)."""
    marker = f"{kind}-{label}".replace(" ", "_")
    found = page.evaluate(
        """([label, kind, marker]) => {
            const l = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === label);
            if (!l) return false;
            let row = l.parentElement;
            const selector = 'input.mantine-' + kind + '-input';
            while (row && !row.querySelector(selector)) row = row.parentElement;
            if (!row) return false;
            row.querySelector(selector).setAttribute('data-dnbv', marker);
            return true;
        }""",
        [label, kind, marker],
    )
    assert found, f"no {kind} for {label!r} in the GUI"
    return page.locator(f'[data-dnbv="{marker}"]')


def open_folder(page, title: str, probe: str) -> None:
    """Expand the GUI folder ``title`` unless its row ``probe`` is already visible."""
    if not page.get_by_text(probe, exact=True).first.is_visible():
        header = page.get_by_text(title, exact=True).first
        # the control panel scrolls on its own: bring the folder's title into it first (a long panel
        # left Playwright's own scrolling waiting on a title below the fold in a second tab)
        # (a second tab's software-rendered first frames can hold its main thread for a while: wait longer)
        header.evaluate("(element) => element.scrollIntoView({block: 'center'})", timeout=90_000)
        header.click(timeout=90_000)
    page.get_by_text(probe, exact=True).first.wait_for(state="visible", timeout=30_000)


def face_facet(client, session, view0: int) -> None:
    """Point this client's camera at facet ``view0`` from outside the dome, so the canvas centre
    shows that facet."""
    dome = session.state.shown.frame.dome
    centre = dome.triangles_in_world[view0].mean(axis=0)
    client.camera.position = dome.target_in_world + (dome.radius + 0.9) * dome.directions[view0]
    client.camera.look_at = centre
    time.sleep(1.5)  # the camera message and a few software-rendered frames


def click_canvas_centre(page) -> None:
    page.bring_to_front()  # a background tab renders no frames
    box = page.locator("canvas").first.bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def dark_pixels(page, selector: str) -> int:
    import imageio.v3 as iio

    image = iio.imread(page.locator(selector).first.screenshot(timeout=60_000))[..., :3].astype(int)
    return int((image.sum(axis=2) < 150).sum())


def free_facet_pixels(image: np.ndarray) -> int:
    """Pixels of a free facet as drawn (yellow at 55 % over white, lit: pale yellow, red ≈ green ≫
    blue); the cloud's tan (red > green > blue) is not counted."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return int(((r > 200) & (g > 200) & (np.abs(r - g) < 25) & (np.minimum(r, g) - b > 25)).sum())


def test_page_connects_and_the_canvas_is_not_blank(main_page, studio):
    import imageio.v3 as iio

    page, client, session = main_page
    page.wait_for_timeout(3000)
    image = iio.imread(page.locator("canvas").first.screenshot(timeout=60_000))[..., :3].astype(int)
    background = np.median(image.reshape(-1, 3), axis=0)
    drawn = np.abs(image - background).sum(axis=2) > 30
    assert drawn.mean() > 0.05, f"only {drawn.mean():.1%} of the canvas differs from the background"
    # the dome's Fig. 6 colours are on screen: yellow free facets and purple occluded ones
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    assert free_facet_pixels(image) > 200, "no yellow (free) facet visible"
    assert ((r > 90) & (b > 100) & (g < r - 20) & (g < b - 20)).sum() > 200, "no purple (occluded) facet visible"
    text = page.inner_text("body")
    decision = session.state.shown.decision
    assert decision.next != decision.start, "the first view shows no move"
    assert f"start {decision.start + 1} → next {decision.next + 1}" in text and "44 views" in text
    # the Weights folder says which reading "fit w from α" uses (a dropdown switches it)
    assert "fit reading" in text and "s·P_total + b, θ_t (as printed)" in text
    # the target has a label, drawn over the 3D view, so it is never hidden inside the cloud
    assert "/workcell/target_label" in {node.name for node in session.view.workcell.nodes}


def test_moving_a_weight_slider_changes_the_planned_view_on_the_server(main_page, studio):
    page, client, session = main_page
    session.planning.reset_to_paper()
    session.planning.set_start(0)
    state = session.state
    before = state.shown.decision.next
    frame, start = state.shown.frame, state.inputs.start
    paper = Weights.paper().as_array()
    for value in (0.0, 0.05, 0.1, 0.2, 0.3, 0.9, 1.0):
        w = paper.copy()
        w[2] = value  # w_dist; "keep Σw = 1" rescales the other three
        others = [0, 1, 3]
        w[others] *= (1 - value) / paper[others].sum()
        expected = next_view(frame, start, Weights.from_array(w / w.sum()), state.inputs.m0).next
        if expected != before:
            break
    else:
        pytest.fail("no w_dist setting moves the demo's plan from view 1")
    field_ = gui_input(page, "w_dist", "NumberInput")
    field_.fill(str(value))
    field_.press("Enter")
    wait_for(
        lambda: session.state.shown.decision.next == expected,
        what=f"the server to plan view {expected + 1} after w_dist = {value}",
    )
    assert session.state.inputs.weights_raw[2] == pytest.approx(value)
    page.wait_for_function(
        "(k) => document.body.innerText.includes('→ next ' + k)", arg=str(expected + 1), timeout=30_000
    )
    session.planning.reset_to_paper()


def play_the_stand_in_and_pause(page, session, play_ms: int) -> None:
    """Show the stand-in sequence, press play in the Dynamic folder, and pause after ``play_ms``."""
    session.planning.select_scene("stand-in")
    open_folder(page, "Dynamic", "tracked paths (Fig. 7f)")
    page.get_by_text("▶ play", exact=True).first.click()
    wait_for(lambda: session.state.playback.playing, what="playback")
    page.wait_for_timeout(play_ms)
    # the button's own click event, not a pointer click: during playback the page redraws the
    # scene at the playback rate, and on a loaded machine playwright's wait for a quiet frame to
    # scroll and aim the pointer outlasts its timeout (seen in CI)
    page.get_by_text("❚❚ pause", exact=True).first.dispatch_event("click")
    wait_for(lambda: not session.state.playback.playing, what="pause")


def test_the_chart_survives_playback_and_marks_the_views(main_page, studio):
    """play → pause → switch scene: the chart still has one point per view, and marks the next
    view (the bug: after playback it drew no lines and no x axis)."""
    page, client, session = main_page
    play_the_stand_in_and_pause(page, session, 3000)
    start = session.state.inputs.start
    assert start == 0  # the sequence's first start (1), kept through playback
    session.planning.select_scene("demo")
    assert session.state.inputs.start is not None
    data = session.panels.inspect.plot.data
    n = session.state.shown.frame.dome.n_views
    assert all(len(column) == n for column in data)
    assert all(np.isfinite(column).all() for column in data), "a column has a non-finite value"
    decision = session.state.shown.decision
    assert np.flatnonzero(data[7] >= 0).tolist() == [decision.next]  # the 'next' marker
    page.wait_for_timeout(1500)
    assert dark_pixels(page, ".uplot") > 300, "the chart draws no curve"


def test_the_status_line_has_a_fixed_height(main_page, studio):
    page, client, session = main_page
    button = page.get_by_text("next ▶", exact=True).first

    def y():
        page.wait_for_timeout(800)
        return button.bounding_box()["y"]

    session.planning.select_scene("demo")
    first = y()
    session.planning.select_scene("stand-in")  # a longer title line
    session.planning.set_weights([0.0, 0.0, 0.0, 0.0])  # plus a warning line
    second = y()
    session.planning.reset_to_paper()
    session.planning.select_scene("demo")
    assert abs(first - second) < 1.0, f"the scene buttons moved by {second - first:.1f} px"


def screen_point(client, page, point) -> tuple[float, float]:
    """Page pixel where ``point`` (world) appears in this client's camera (a pinhole with the
    camera's vertical field of view over the canvas)."""
    camera = client.camera
    box = page.locator("canvas").first.bounding_box()
    position, look_at, up = (np.asarray(v, dtype=float) for v in (camera.position, camera.look_at, camera.up_direction))
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, up) / np.linalg.norm(np.cross(forward, up))
    true_up = np.cross(right, forward)
    d = np.asarray(point, dtype=float) - position
    f = (box["height"] / 2) / np.tan(camera.fov / 2)
    return (
        box["x"] + box["width"] / 2 + f * (d @ right) / (d @ forward),
        box["y"] + box["height"] / 2 - f * (d @ true_up) / (d @ forward),
    )


def test_a_click_on_a_rim_index_label_selects_its_own_facet(main_page, studio):
    """From the app's own oblique framing, a click on the index label of a rim facet inspects that
    facet, not a neighbour (the bug: a click near label 30 chose 41). Labels sit on their own
    facet, and those of the far side are hidden behind the near facets."""
    page, client, session = main_page
    session.planning.select_scene("demo")
    session.display.set_robot_visible(False)  # the arm would catch some of the clicks (it does in use too)
    session.view.frame_all(client)
    time.sleep(1.5)
    try:
        dome = session.state.shown.frame.dome
        eye = np.asarray(client.camera.position, dtype=float)
        panel_left = page.get_by_text("Scene", exact=True).first.bounding_box()["x"] - 30  # the GUI covers the right
        checked = []
        for view in range(dome.n_views):
            centre = dome.triangles_in_world[view].mean(axis=0)
            facing = dome.directions[view] @ (eye - centre) / np.linalg.norm(eye - centre)
            x, y = screen_point(client, page, session.view.dome.labels[view].position)
            if facing < 0.15 or x > panel_left:
                continue  # seen from behind or edge-on, or under the GUI panel
            page.bring_to_front()
            page.mouse.click(x, y)
            wait_for(
                lambda view=view: session.state.selection.view == view,
                timeout=10,
                what=f"facet {view + 1} selected by a click on its label",
            )
            checked.append(view + 1)
        # the grazing ones near the rim are those the old labels (outside the dome) sent to a neighbour
        assert len(checked) >= 12 and dome.theta[np.array(checked) - 1].max() > np.radians(35), checked
    finally:
        session.display.set_robot_visible(True)


def label_file(dataset, name="browser") -> Path:
    return dataset / "labels" / f"person-{name}.json"


def start_labelling(page, session, name="browser"):
    open_folder(page, "Labelling", "labeller")
    field_ = gui_input(page, "labeller", "TextInput")
    field_.fill(name)
    field_.press("Enter")
    wait_for(lambda: session.state.labelling.labeller == name, what="the labeller name on the server")
    page.get_by_text("labelling mode", exact=True).click()
    wait_for(lambda: session.state.labelling.enabled, what="labelling mode on the server")


def test_clicking_a_facet_in_labelling_mode_adds_that_label_to_the_file(main_page, studio, dataset):
    page, client, session = main_page
    session.planning.select_scene("demo")
    session.planning.reset_to_paper()
    session.planning.set_start(0)
    start_labelling(page, session)
    start = session.state.inputs.start
    view = 35  # a low facet, away from the start and the planned view
    face_facet(client, session, view)
    click_canvas_centre(page)
    path = label_file(dataset)
    wait_for(
        lambda: path.exists() and ("demo", start + 1) in labels_api.read_labels(path).lookup(),
        what="the label in the labeller's file",
    )
    assert labels_api.read_labels(path).lookup()[("demo", start + 1)] == view + 1
    # on to the next unlabelled start (the click's handler saves first, then moves on: wait for it)
    wait_for(lambda: session.state.inputs.start != start, what="the next unlabelled start")
    page.wait_for_function("() => document.body.innerText.includes('1 of 41')", timeout=30_000)
    assert path.stat().st_mode & 0o044 == 0o044, "label files are shared: readable by group and others"


def test_two_browsers_label_different_scenes_at_once(browser, main_page, studio, dataset):
    """Each tab has its own session: scene, start, labeller and mode; both files come out exact."""
    first, first_client, first_session = main_page
    second, second_client, second_session = open_page(browser, studio)
    try:
        if not first_session.state.labelling.enabled:
            start_labelling(first, first_session)
        second_session.planning.select_scene("copy")
        assert first_session.state.inputs.scene == "demo" and second_session.state.inputs.scene == "copy"
        start_labelling(second, second_session, "second")
        assert not (first_session.state.labelling.path == second_session.state.labelling.path)
        path_a, path_b = label_file(dataset), label_file(dataset, "second")
        count_a = len(labels_api.read_labels(path_a).labels) if path_a.exists() else 0
        start_a, start_b = first_session.state.inputs.start, second_session.state.inputs.start
        first.bring_to_front()
        face_facet(first_client, first_session, 33)
        second.bring_to_front()
        face_facet(second_client, second_session, 40)
        click_canvas_centre(first)
        click_canvas_centre(second)
        wait_for(
            lambda: path_b.exists() and len(labels_api.read_labels(path_a).labels) == count_a + 1,
            what="both pages' labels in their files",
        )
        a, b = labels_api.read_labels(path_a), labels_api.read_labels(path_b)
        assert a.lookup()[("demo", start_a + 1)] == 34
        assert b.lookup() == {("copy", start_b + 1): 41} and b.labeller == "second"
        second.bring_to_front()
        second.wait_for_function("() => document.body.innerText.includes('1 of 41')", timeout=30_000)
        first.bring_to_front()
        first.wait_for_function(
            "(t) => document.body.innerText.includes(t)", arg=f"{count_a + 1} of 41", timeout=30_000
        )
        assert first_session.state.inputs.scene == "demo"  # the other tab's scene never leaks in
    finally:
        second.close()


def test_an_exported_scene_opens_offline(browser, studio, main_page, tmp_path):
    import imageio.v3 as iio

    page0, client, session = main_page
    studio.library.exports_dir = tmp_path
    html, _ = session.export.export_scene("offline")
    page = browser.new_page()
    requests = []
    page.route(
        "**/*",
        lambda route: (
            requests.append(route.request.url),
            route.continue_() if route.request.url.startswith(("file:", "data:", "blob:")) else route.abort(),
        ),
    )
    page.goto(html.as_uri())
    page.wait_for_selector("canvas", timeout=60_000)
    page.wait_for_timeout(4000)
    image = iio.imread(page.locator("canvas").first.screenshot(timeout=60_000))[..., :3].astype(int)
    assert free_facet_pixels(image) > 200, "the exported dome is not drawn"
    assert not [u for u in requests if not u.startswith(("file:", "data:", "blob:"))], (
        "the page fetched from the network"
    )
    page.close()


def test_a_facet_clicked_on_a_sequence_frame_after_playback_labels_that_frame(main_page, studio, dataset):
    """Issue 20.1 as a user met it: label a scene, open the sequence, play, pause, click a facet.
    The label lands in the labeller's file as that frame's (sequence, frame, start, next), the
    scene's case stays as it was, the notification names the frame, and a compared file's label of
    the scene at the same start is not shown on the sequence frame."""
    page, client, session = main_page
    session.planning.select_scene("demo")
    if not session.state.labelling.enabled:
        start_labelling(page, session)
    path = label_file(dataset)
    if not path.exists() or not labels_api.read_labels(path).labels:
        session.labelling.click(5)
    before = labels_api.read_labels(path)
    other = dataset / "labels" / "person-compared.json"
    now = labels_api.utc_now()
    cases = tuple(labels_api.Label("demo", v, 44, "compared", now) for v in range(1, 45))
    labels_api.write_labels(other, labels_api.LabelFile("compared", "person", None, now, cases))
    session.labelling.refresh_files()
    session.labelling.set_truth("person-compared.json")
    play_the_stand_in_and_pause(page, session, 2500)
    state = session.state
    k, held = state.shown.frame_index, state.shown.view
    # the status line follows the paused frame (a loaded machine's page takes its time)
    page.wait_for_function("(t) => document.body.innerText.includes(t)", arg=f"frame {k} of 3", timeout=30_000)
    assert "label (person-compared.json)" not in page.inner_text("body")
    view = 33 if held != 32 else 35
    face_facet(client, session, view)
    click_canvas_centre(page)
    wait_for(
        lambda: labels_api.read_labels(path).sequence_labels,
        what="the sequence label in the labeller's file",
    )
    after = labels_api.read_labels(path)
    assert after.sequence_lookup() == {("stand-in", k, held + 1): view + 1}
    assert after.lookup() == before.lookup(), "a scene's case changed"
    assert labels_api.read_labels(other).lookup() == {("demo", v): 44 for v in range(1, 45)}
    saved = ("success", f"Label saved: stand-in frame {k}: start {held + 1} → next {view + 1}")
    # the click's handler writes the file, then notifies: wait for it (under load the file came first)
    wait_for(lambda: session.ctx.log[-1] == saved, timeout=10, what=f"the notification {saved}")
    page.wait_for_function(
        "(t) => document.body.innerText.includes(t)", arg=f"stand-in frame {k}: start", timeout=30_000
    )
    session.labelling.set_truth("(none)")


def on_top(page, label: str) -> str:
    """ "on top" when the GUI row labelled ``label``, scrolled into the panel, is what the page
    shows at its label's centre; else what covers it (a collapsed folder clips its rows without
    hiding them, so Playwright's is_visible would still say yes)."""
    return page.evaluate(
        """(label) => {
            const l = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === label);
            if (!l) return 'no such label';
            l.scrollIntoView({block: 'center'});
            const r = l.getBoundingClientRect();
            const hit = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
            if (hit !== null && (hit === l || l.contains(hit) || hit.contains(l))) return 'on top';
            return 'covered by ' + (hit === null ? 'nothing' : hit.outerHTML.slice(0, 60));
        }""",
        label,
    )


def test_layers_shows_a_checkbox_per_sensor_when_first_opened(main_page, studio):
    """Scene → Layers → sensors: one checkbox per sensor, on screen the first time Layers is
    opened (the bug: the sensors folder stayed 0 px high until closed and opened again)."""
    page, client, session = main_page
    session.planning.select_scene("demo")
    names = [c.sensor for c in session.state.shown.frame.scene.clouds]
    wait_for(lambda: set(session.panels.scene.sensors) == set(names), what="the sensor checkboxes")
    open_folder(page, "Layers", "point size (m)")
    try:
        page.wait_for_timeout(1000)  # the folder's opening transition
        for name in names:
            wait_for(lambda name=name: on_top(page, name) == "on top", timeout=10, what=f"the checkbox of {name}")
    finally:
        page.get_by_text("Layers", exact=True).first.click()  # closed again, as the other tests expect


def test_the_export_caption_covers_nothing_of_the_3d_view(browser, studio, main_page, tmp_path):
    """The caption of an exported page sits in the title bar, above the canvas (the bug: a 3D label
    over the dome, covering facet indices)."""
    page0, client, session = main_page
    session.planning.select_scene("demo")
    studio.library.exports_dir = tmp_path
    html, _ = session.export.export_scene("caption")
    decision = session.state.shown.decision
    page = browser.new_page()
    try:
        page.goto(html.as_uri())
        canvas = page.locator("canvas").first
        canvas.wait_for(timeout=60_000)
        caption = page.get_by_text(f"start {decision.start + 1} → next {decision.next + 1}", exact=True).first
        caption.wait_for(timeout=30_000)
        text, view = caption.bounding_box(), canvas.bounding_box()
        assert text["y"] + text["height"] <= view["y"] + 0.5, f"the caption {text} lies over the 3D view {view}"
    finally:
        page.close()
