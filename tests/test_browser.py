"""The app in a real browser: Playwright for Python driving Debian's /usr/bin/chromium (headless,
WebGL through SwiftShader). `playwright install` cannot download browsers here, so the tests use
the system chromium through ``executable_path`` and skip, saying so, when it is missing
(`make test` and .ci/run install it: scripts/browser-deps.sh)."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-renderer-backgrounding", "--disable-background-timer-throttling",
         "--disable-backgrounding-occluded-windows"]

if not CHROMIUM.exists():
    pytest.skip(f"browser tests skipped: Debian chromium not found at {CHROMIUM} "
                "(install it with `bash scripts/browser-deps.sh`, which `make test` runs)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="browser tests skipped: the playwright package is not "
                               "installed (pip install -e '.[test]')")
try:
    import planner.labels as labels_api
except ImportError:  # pragma: no cover - until planner.labels exists
    labels_api = None
needs_labels = pytest.mark.skipif(labels_api is None, reason="planner.labels is needed for the labelling tests")

from dnbv_viz import sources  # noqa: E402
from dnbv_viz.app import Studio  # noqa: E402
from planner.objective import Weights  # noqa: E402
from planner.tracking import next_view  # noqa: E402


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
def studio(dataset):
    app = Studio(dataset_dir=dataset, port=0, catalog=sources.Catalog(dataset), animate=False, preload=False)
    app.clouds.max_points = 20_000  # SwiftShader renders on the CPU: keep the frames cheap
    app.launch(wait=True, scene="demo")
    yield app
    app.stop()


@pytest.fixture(scope="module")
def browser():
    profile = tempfile.mkdtemp(prefix="dnbv-chromium-")  # a fresh --user-data-dir
    with sync_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, args=FLAGS, viewport={"width": 960, "height": 600})
        try:
            yield context
        finally:
            context.close()
    shutil.rmtree(profile, ignore_errors=True)


def open_page(browser, studio):
    """A new tab on the app; returns (page, its ClientHandle on the server)."""
    known = set(studio.server.get_clients())
    page = browser.new_page()
    page.goto(studio.url)
    wait_for(lambda: set(studio.server.get_clients()) - known, what="the page's websocket client")
    client_id = (set(studio.server.get_clients()) - known).pop()
    page.wait_for_selector("canvas", timeout=30_000)
    wait_for(lambda: "DNBV Studio" in page.inner_text("body"), what="the GUI panel")
    return page, studio.server.get_clients()[client_id]


@pytest.fixture(scope="module")
def main_page(browser, studio):
    """One tab kept open for the module's tests (loading the app costs seconds in SwiftShader)."""
    page, client = open_page(browser, studio)
    yield page, client
    page.close()


def gui_input(page, label: str, kind: str) -> "sync_api.Locator":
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
        }""", [label, kind, marker])
    assert found, f"no {kind} for {label!r} in the GUI"
    return page.locator(f'[data-dnbv="{marker}"]')


def open_folder(page, title: str, probe: str) -> None:
    """Expand the GUI folder ``title`` unless its row ``probe`` is already visible."""
    if not page.get_by_text(probe, exact=True).first.is_visible():
        page.get_by_text(title, exact=True).first.click()
    page.get_by_text(probe, exact=True).first.wait_for(state="visible", timeout=30_000)


def face_facet(client, studio, view0: int) -> None:
    """Point this client's camera at facet ``view0`` from outside the dome, so the canvas centre
    shows that facet."""
    dome = studio.frame.dome
    centre = dome.triangles_in_world[view0].mean(axis=0)
    client.camera.position = dome.target_in_world + (dome.radius + 0.9) * dome.directions[view0]
    client.camera.look_at = centre
    time.sleep(1.5)  # the camera message and a few software-rendered frames


def click_canvas_centre(page) -> None:
    page.bring_to_front()  # a background tab renders no frames
    box = page.locator("canvas").first.bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def test_page_connects_and_the_canvas_is_not_blank(main_page, studio):
    import imageio.v3 as iio

    page, client = main_page
    page.wait_for_timeout(3000)
    image = iio.imread(page.locator("canvas").first.screenshot(timeout=60_000))[..., :3].astype(int)
    background = np.median(image.reshape(-1, 3), axis=0)
    drawn = np.abs(image - background).sum(axis=2) > 30
    assert drawn.mean() > 0.05, f"only {drawn.mean():.1%} of the canvas differs from the background"
    # the dome's Fig. 6 colours are on screen: yellow free facets and purple occluded ones
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    assert ((r > 180) & (g > 150) & (b < 150)).sum() > 200, "no yellow (free) facet visible"
    assert ((r > 90) & (b > 100) & (g < r - 20) & (g < b - 20)).sum() > 200, "no purple (occluded) facet visible"
    text = page.inner_text("body")
    assert "start 1 → next" in text and "44 views" in text


def test_moving_a_weight_slider_changes_the_planned_view_on_the_server(main_page, studio):
    studio.reset_to_paper()
    studio.set_start(0)
    page, client = main_page
    before = studio.decision.next
    frame, start = studio.frame, studio.start
    paper = Weights.paper().as_array()
    for value in (0.0, 0.05, 0.1, 0.2, 0.3, 0.9, 1.0):
        w = paper.copy()
        w[2] = value  # w_dist; "keep Σw = 1" rescales the other three
        others = [0, 1, 3]
        w[others] *= (1 - value) / paper[others].sum()
        expected = next_view(frame, start, Weights.from_array(w / w.sum()), studio.m0).next
        if expected != before:
            break
    else:
        pytest.fail("no w_dist setting moves the demo's plan from view 1")
    field = gui_input(page, "w_dist", "NumberInput")
    field.fill(str(value))
    field.press("Enter")
    wait_for(lambda: studio.decision is not None and studio.decision.next == expected,
             what=f"the server to plan view {expected + 1} after w_dist = {value}")
    assert studio.weights_raw[2] == pytest.approx(value)
    page.wait_for_function("(k) => document.body.innerText.includes('→ next ' + k)", arg=str(expected + 1),
                           timeout=30_000)
    studio.reset_to_paper()


def label_file(dataset) -> Path:
    return dataset / "labels" / "person-browser.json"


def start_labelling(page, studio):
    open_folder(page, "Labelling", "labeller")
    field = gui_input(page, "labeller", "TextInput")
    field.fill("browser")
    field.press("Enter")
    wait_for(lambda: studio.labeller == "browser", what="the labeller name on the server")
    page.get_by_text("labelling mode", exact=True).click()
    wait_for(lambda: studio.labelling, what="labelling mode on the server")


@needs_labels
def test_clicking_a_facet_in_labelling_mode_adds_that_label_to_the_file(main_page, studio, dataset):
    studio.reset_to_paper()
    studio.set_start(0)
    page, client = main_page
    start_labelling(page, studio)
    start = studio.start
    view = 35  # a low facet, away from the start, the planned view and the arm
    face_facet(client, studio, view)
    click_canvas_centre(page)
    path = label_file(dataset)
    wait_for(lambda: path.exists() and ("demo", start + 1) in labels_api.read_labels(path).lookup(),
             what="the label in the labeller's file")
    assert labels_api.read_labels(path).lookup()[("demo", start + 1)] == view + 1
    assert studio.start != start  # on to the next unlabelled start
    page.wait_for_function("() => document.body.innerText.includes('1 of 41')", timeout=30_000)


@needs_labels
def test_a_second_page_sees_the_change_and_two_pages_label_at_once(browser, main_page, studio, dataset):
    path = label_file(dataset)
    first, first_client = main_page
    second, second_client = open_page(browser, studio)
    if not studio.labelling or studio.labeller != "browser":
        start_labelling(first, studio)
    for page in (first, second):
        open_folder(page, "Labelling", "labeller")
    count = len(labels_api.read_labels(path).labels) if path.exists() else 0
    first.bring_to_front()
    face_facet(first_client, studio, 33)
    second.bring_to_front()
    face_facet(second_client, studio, 40)
    click_canvas_centre(first)
    click_canvas_centre(second)
    wait_for(lambda: path.exists() and len(labels_api.read_labels(path).labels) == count + 2,
             what="both pages' labels in the file")
    nexts = {label.next for label in labels_api.read_labels(path).labels}
    assert {34, 41} <= nexts
    progress = f"{count + 2} of 41"
    for page in (first, second):  # GUI state is shared: both pages show the new progress
        page.bring_to_front()
        page.wait_for_function("(t) => document.body.innerText.includes(t)", arg=progress, timeout=30_000)
    second.close()


def test_an_exported_scene_opens_offline(browser, studio, tmp_path):
    import imageio.v3 as iio

    studio.exports_dir = tmp_path
    html, _ = studio.export_scene("offline")
    page = browser.new_page()
    requests = []
    page.route("**/*", lambda route: (requests.append(route.request.url),
                                      route.continue_() if route.request.url.startswith(("file:", "data:", "blob:"))
                                      else route.abort()))
    page.goto(html.as_uri())
    page.wait_for_selector("canvas", timeout=60_000)
    page.wait_for_timeout(4000)
    image = iio.imread(page.locator("canvas").first.screenshot(timeout=60_000))[..., :3].astype(int)
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    assert ((r > 180) & (g > 150) & (b < 150)).sum() > 200, "the exported dome is not drawn"
    assert not [u for u in requests if not u.startswith(("file:", "data:", "blob:"))], "the page fetched from the network"
    page.close()
