"""The DNBV Studio server: shared state, wiring between the GUI, the planner and the layers.

`Studio` owns one Viser server, the planner inputs the GUI edits (scene, start view, weights,
α, m0), the planner's answer (a `planner.tracking.Decision`) and the layers that draw it.
Every decision is a `planner/` call, the same ones the CLI makes: `prepare_frame` per scene or
sequence frame, `next_view` per change, `planner.labels.add_label` per labelling click,
`planner.training.fit_weights` for "fit w from α". Nothing here scores, ranks or labels views.

Threads: Viser runs GUI and click callbacks in a thread pool (one per event), so every state
change takes ``Studio.lock`` (re-entrant: setting a GUI handle's value server-side fires its
on_update synchronously, in the same thread). Slow work (loading scenes, building missing
data, the weight fit, the tracked paths, playback) runs in worker threads and only takes the
lock to swap in its result. The planner's non-thread-safe parts sit behind
`dnbv_viz.sources.PLANNER_LOCK`. View indices are 0-based in this module's state and 1-based
in everything a person reads (GUI, label files, notifications), as in the planner.
"""

from __future__ import annotations

import contextlib
import dataclasses
import ipaddress
import sys
import threading
import time
import traceback
from collections import deque
from pathlib import Path

import numpy as np
import viser

from dnbv_viz import sources
from dnbv_viz.layers import (CURRENT, PLANNED, SUPERVISOR, CloudLayer, DomeLayer, RobotLayer, VoxelLayer,
                             WorkcellLayer, facet_colours, height_colours, render_points, subsample)
from dnbv_viz.sources import DEMO, Catalog, FrameCache, describe_error
from planner.errors import InputError
from planner.objective import Weights

PAPER_ALPHAS = (0.5, 1.0, 2.0)  # α_s, α_d, α_θ of the paper's fit (sec. 7.2)
PAPER_M0 = 3
PREVIEW_SIZE = (256, 212)  # px: a Kinect V2 depth image at half resolution
PREVIEW_F = 365.0 / 2  # px
PREVIEW_POINTS = 120_000
PLAYBACK_POINTS = 60_000  # cloud points sent per frame while the sequence plays (and in recordings)


def workcell_key(scene) -> tuple:
    """What the workcell layer draws of a scene: redrawn only when this changes."""
    mount = scene.mount
    return (tuple(np.round(scene.target_in_world, 6)), tuple(scene.workcell_min), tuple(scene.workcell_max),
            mount.key(), tuple((s.name, s.transform_sensor_to_world.tobytes(), s.width, s.height, s.fy)
                               for s in scene.sensors))


def is_loopback(host: str) -> bool:
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Studio:
    """The app. ``launch()`` loads the first scene; ``stop()`` ends the server and the workers.

    dataset_dir: the dataset folder (default <repo>/datasets). catalog: what the scene dropdown
    offers (default `sources.Catalog(dataset_dir)`). exports_dir: where Export writes
    (default <repo>/static/exports). animate: play the robot's move in a loop. preload: load
    the other scenes in the background after the first (fast switching, agreement over all).
    """

    def __init__(self, dataset_dir: Path | None = None, host: str = "127.0.0.1", port: int = 8080,
                 catalog: Catalog | None = None, exports_dir: Path | None = None, animate: bool = True,
                 preload: bool = True, verbose: bool = False):
        self.dataset_dir = Path(dataset_dir) if dataset_dir is not None else None
        self.exports_dir = Path(exports_dir) if exports_dir is not None else sources.EXPORTS_DIR
        self.catalog = catalog if catalog is not None else Catalog(self.dataset_dir)
        self.preload_enabled = preload
        self.lock = threading.RLock()
        self._local = threading.local()
        self.log: deque[tuple[str, str]] = deque(maxlen=1000)  # (level, text) of the notifications
        self.verbose = verbose
        self.cache = FrameCache(maxsize=max(16, len(self.catalog.entries) + 4))
        self.scene_errors: dict[str, str] = {}
        self._display_cache = FrameCache(maxsize=max(16, len(self.catalog.entries) + 4))

        # Planner inputs (what the GUI edits).
        self.weights_raw = Weights.paper().as_array()
        self.alphas = PAPER_ALPHAS
        self.m0 = PAPER_M0
        self.colour_mode = "state"
        # Planner state.
        self.scene_name: str | None = None
        self.prepared: sources.Prepared | None = None
        self.start: int | None = None
        self.decision = None
        self.plan_error: str | None = None
        self.selected: int | None = None
        self.last_replan_ms = float("nan")
        self.last_switch_ms = float("nan")
        self.fit_result = None
        # Dynamic sequence.
        self.sequence = None
        self.sequence_name: str | None = None
        self.frame_index = 0
        self.light_frames: dict[int, sources.Prepared] = {}
        self.display_clouds: dict[int, dict] = {}  # frame → clouds thinned for playback
        self.tracks: dict = {}  # start view (0-based) → planner.sequence_tracking.Track
        self.paths_note = ""
        self.playing = False
        self.speed = 1.0
        self.playback_fps = float("nan")
        # Labels.
        self.labeller = ""
        self.label_path: Path | None = None
        self.label_file = None
        self.label_error: str | None = None
        self.labelling = False
        self.undo_stack: list[tuple[Path, str, int, int | None]] = []  # (file, scene, start1, previous next1)
        self.truth_path: Path | None = None
        self.truth = None
        self.truth_error: str | None = None
        self.agreement_text = ""
        # Display options.
        self.voxel_mode = "off"
        self.show_occluders = False
        self.preview_image: np.ndarray | None = None
        self.preview_view: int | None = None
        self._preview_key = None
        self._preview_request = None
        self._preview_wake = threading.Event()

        self.server = viser.ViserServer(host=host, port=port, label="DNBV Studio", verbose=verbose)
        # A client can ask Viser for a public share URL (a tunnel to the internet) even with the
        # share button hidden: a labelling tool bound to 127.0.0.1 must not offer that.
        self.server.request_share_url = self._refuse_share_url
        self.server.scene.set_up_direction("+z")
        self._workcell_key = None
        self.workcell = WorkcellLayer(self.server)
        self.clouds = CloudLayer(self.server)
        self.dome = DomeLayer(self.server, self._facet_clicked)
        self.voxels = VoxelLayer(self.server)
        self.robot = RobotLayer(self.server)
        self.robot.loop = animate
        self.animate = animate

        from dnbv_viz.panels import Panels  # panels call back into this object

        self.panels = Panels(self)
        self._workers: list[threading.Thread] = []
        self._stop = threading.Event()
        self._agreement_wake = threading.Event()
        self._paths_wake = threading.Event()
        self._export_lock = threading.Lock()
        self._spawn(self._agreement_worker, "agreement")
        self._spawn(self._paths_worker, "paths")
        self._play_wake = threading.Event()
        self._spawn(self._playback_worker, "playback")
        self._spawn(self._preview_worker, "preview")
        self._pick_default_truth()

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        return f"http://{shown}:{self.port}"

    def launch(self, wait: bool = True, scene: str | None = None) -> None:
        """Load the first scene (``scene`` or the catalogue's first; if it fails, the next that
        loads) — in the caller's thread if ``wait``, else in a worker — then preload the others
        in the background if enabled."""
        first = scene or self.catalog.names[0]
        order = [first] + [n for n in self.catalog.names if n != first]

        def show_first():
            any(self.select_scene(name) for name in order)

        def run():
            show_first()
            if self.preload_enabled:
                self._preload()

        if wait:
            show_first()
            if self.preload_enabled:
                self._spawn(self._preload, "preload")
        else:
            self._spawn(run, "startup")

    def stop(self) -> None:
        self._stop.set()
        self.playing = False
        self._play_wake.set()
        self._agreement_wake.set()
        self._paths_wake.set()
        self._preview_wake.set()
        self.robot.stop()
        self.server.stop()

    def _refuse_share_url(self, verbose: bool = True) -> None:
        self.notify(None, "Share URL", "public share links are disabled in DNBV Studio", "warning")
        return None

    def _spawn(self, target, name: str) -> threading.Thread:
        thread = threading.Thread(target=self._guarded(target), name=f"dnbv-{name}", daemon=True)
        self._workers.append(thread)
        thread.start()
        return thread

    def _guarded(self, target):
        def run():
            try:
                target()
            except Exception as error:  # a worker must report, never die silently
                traceback.print_exc()
                self.notify(None, "Internal error", describe_error(error), "error")

        return run

    # ------------------------------------------------------------------ helpers
    @contextlib.contextmanager
    def quiet(self):
        """GUI values set inside this block do not trigger their callbacks (this thread only)."""
        self._local.quiet = getattr(self._local, "quiet", 0) + 1
        try:
            yield
        finally:
            self._local.quiet -= 1

    @property
    def is_quiet(self) -> bool:
        return getattr(self._local, "quiet", 0) > 0

    def notify(self, client, title: str, body: str, level: str = "info") -> None:
        """A notification to ``client`` (the one who acted) or, without one, to every client;
        always logged (and printed to stderr when verbose or an error)."""
        self.log.append((level, f"{title}: {body}"))
        if level == "error" or self.verbose:
            print(f"dnbv serve: {level}: {title}: {body}", file=sys.stderr, flush=True)
        color = {"error": "red", "warning": "yellow", "success": "green"}.get(level, "blue")
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, color=color, auto_close_seconds=None if level == "error" else 6.0)
            except Exception:
                pass  # a client that just disconnected

    def _progress(self, panel: str):
        def report(message: str = "", fraction: float | None = None, *rest) -> None:
            if isinstance(message, (int, float)) and fraction is None:
                message, fraction = "", float(message)
            elif isinstance(message, (int, float)) and isinstance(fraction, (int, float)):
                message, fraction = f"{message}/{fraction}", float(message) / max(float(fraction), 1e-12)
            self.panels.progress(panel, str(message), None if fraction is None else float(fraction))

        return report

    @property
    def frame(self):
        return None if self.prepared is None else self.prepared.frame

    def weights_used(self) -> Weights | None:
        """The weights the planner gets: the sliders divided by their sum (the argmax of eq. 15
        does not change when all weights are scaled by the same factor). None if they sum to 0."""
        w = np.asarray(self.weights_raw, dtype=np.float64)
        total = float(w.sum())
        if not np.all(np.isfinite(w)) or np.any(w < 0) or total <= 0:
            return None
        return Weights.from_array(w / total)

    def reachable_views(self) -> np.ndarray:
        return np.flatnonzero(self.frame.kinematics.reachable) if self.frame is not None else np.zeros(0, int)

    # ------------------------------------------------------------------ scenes
    def select_scene(self, name: str, client=None) -> bool:
        """Show ``name`` (a scene or the dynamic sequence). On failure: a notification, the
        dropdown goes back to the scene shown before, the other scenes stay usable."""
        try:
            entry = self.catalog.entry(name)
        except InputError as error:
            self.notify(client, "Unknown scene", str(error), "error")
            self._revert_scene_dropdown()
            return False
        if entry.kind == "sequence":
            return self._select_sequence(name, client)
        started = time.perf_counter()
        prepared = self.cache.get((name, 0))
        if prepared is None:
            try:
                prepared = self._load_static(name)
            except Exception as error:
                self.scene_errors[name] = describe_error(error)
                self.notify(client, f"Scene {name} could not be loaded", describe_error(error), "error")
                self.panels.progress("scene", "", None)
                self._revert_scene_dropdown()
                self.panels.refresh_scene()
                return False
        with self.lock:
            self._pause_playback()
            self.sequence, self.sequence_name = None, None
            self.light_frames, self.display_clouds, self.tracks = {}, {}, {}
            self.dome.draw_paths([])
            self.scene_name = name
            self._install(prepared, redraw_workcell=True)
            with self.quiet():
                self.panels.scene.scene.value = name
            self.panels.refresh_dynamic()
            self.panels.refresh_labelling()
        self.last_switch_ms = (time.perf_counter() - started) * 1e3
        return True

    def _load_static(self, name: str) -> sources.Prepared:
        progress = self._progress("scene")
        progress(f"loading {name}", 0.0)
        scene = self.catalog.load(name, progress)
        progress(f"voxel map, occluders and IK for {name}", 0.9)
        prepared = sources.prepare(scene)
        self.cache.put((name, 0), prepared)
        self.scene_errors.pop(name, None)
        self.panels.progress("scene", "", None)
        return prepared

    def _preload(self) -> None:
        """Load every other static scene once, in the background (switching is then instant and
        the agreement covers every scene). Errors are kept per scene and shown in the GUI."""
        for name in self.catalog.static_names():
            if self._stop.is_set():
                return
            if self.cache.get((name, 0)) is not None or name in self.scene_errors:
                continue
            try:
                self._load_static(name)
            except Exception as error:
                self.scene_errors[name] = describe_error(error)
                self.panels.progress("scene", "", None)
                self.notify(None, f"Scene {name} could not be loaded", describe_error(error), "error")
            self.panels.refresh_scene()
            self.panels.refresh_labelling()
            self._agreement_wake.set()

    def _revert_scene_dropdown(self) -> None:
        with self.lock, self.quiet():
            shown = self.sequence_name or self.scene_name
            if shown is not None:
                self.panels.scene.scene.value = shown

    def _install(self, prepared: sources.Prepared, redraw_workcell: bool, start0: int | None = None,
                 display: dict | None = None) -> None:
        """Make ``prepared`` the shown frame (lock held) and replan. display: clouds already
        thinned for drawing (`CloudLayer.prepare`), else they are drawn from the frame's scene."""
        frame = prepared.frame
        self.prepared = prepared
        if not self.dome.same_geometry(frame.dome):
            self.dome.build(frame.dome)
            self.selected = None
        key = workcell_key(frame.scene)
        if redraw_workcell and key != self._workcell_key:
            self.workcell.draw(frame.scene)
            self.robot.set_mount(frame.scene.mount.transform_base_to_world)
            self._set_initial_camera(frame)
            self._workcell_key = key
        if display is None and frame.scene.clouds:
            display = self._static_display(prepared)
        if display is not None:
            self.clouds.show(display)
        reachable = np.flatnonzero(frame.kinematics.reachable)
        if start0 is None:
            start0 = self.start
        if start0 is None or not (0 <= start0 < frame.dome.n_views) or not frame.kinematics.reachable[start0]:
            start0 = int(reachable[0]) if len(reachable) else None
        self.start = start0
        self.panels.set_start_options(reachable, start0)
        self.panels.refresh_scene_layers(frame.scene)
        self._redraw_voxels()
        self.replan()

    def _static_display(self, prepared: sources.Prepared) -> dict:
        """The frame's clouds thinned and coloured for drawing, kept per frame and point budget."""
        key = (id(prepared), self.clouds.max_points)
        cached = self._display_cache.get(key)
        if cached is not None and cached[0] is prepared:  # the entry keeps its frame: ids are not reused
            return cached[1]
        display = self.clouds.prepare(prepared.frame.scene)
        self._display_cache.put(key, (prepared, display))
        return display

    def _set_initial_camera(self, frame) -> None:
        target = frame.dome.target_in_world
        up = frame.dome.normal_in_world
        eye = target + np.array([0.3, -1.5, 0.0]) + 1.2 * up  # from the -y side, between its two sensors
        self.server.initial_camera.position = tuple(eye)
        self.server.initial_camera.look_at = tuple(target + 0.15 * up)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    def step_scene(self, step: int, client=None) -> None:
        names = self.catalog.names
        current = self.sequence_name or self.scene_name
        i = names.index(current) if current in names else 0
        self.select_scene(names[(i + step) % len(names)], client)

    # ------------------------------------------------------------------ start view and planning
    def set_start(self, view0: int, client=None) -> bool:
        with self.lock:
            frame = self.frame
            if frame is None:
                return False
            if not (0 <= view0 < frame.dome.n_views) or not frame.kinematics.reachable[view0]:
                reason = "no such view" if not (0 <= view0 < frame.dome.n_views) else f"unreachable ({frame.kinematics.reasons[view0]})"
                self.notify(client, "Start view", f"view {view0 + 1} cannot be a start: {reason}", "warning")
                self.panels.set_start_options(self.reachable_views(), self.start)
                return False
            self.start = int(view0)
            with self.quiet():
                self.panels.scene.start.value = str(view0 + 1)
            self.replan()
            return True

    def step_start(self, step: int, client=None) -> None:
        with self.lock:
            reachable = list(self.reachable_views())
            if not reachable:
                return
            i = reachable.index(self.start) if self.start in reachable else 0
            self.set_start(int(reachable[(i + step) % len(reachable)]), client)

    def go_to_planned(self, client=None) -> None:
        """Execute the planned move: the next view becomes the start."""
        with self.lock:
            if self.decision is not None:
                self.set_start(int(self.decision.next), client)

    def replan(self) -> None:
        """next_view for the shown frame, start, weights and m0, then redraw what depends on it."""
        from planner.tracking import next_view

        with self.lock:
            started = time.perf_counter()
            frame, weights = self.frame, self.weights_used()
            if frame is None or self.start is None:
                self.decision, self.plan_error = None, "no reachable start view" if frame is not None else None
            elif weights is None:
                self.decision, self.plan_error = None, "the weights sum to 0: nothing to plan with"
            else:
                try:
                    self.decision = next_view(frame, self.start, weights, self.m0)
                    self.plan_error = None
                except (InputError, ValueError) as error:
                    self.decision, self.plan_error = None, describe_error(error)
            self.redraw_plan()
            self.last_replan_ms = (time.perf_counter() - started) * 1e3
            self._agreement_wake.set()

    def redraw_plan(self) -> None:
        """Dome colours, frustums, arrows, robot, inspect panel and status from the decision."""
        with self.lock, self.server.atomic():
            frame, decision, poses = self.frame, self.decision, None if self.prepared is None else self.prepared.camera_poses
            if frame is None:
                return
            if decision is not None:
                self.dome.recolour(facet_colours(decision, frame.kinematics, self.colour_mode))
                self.dome.frustum("current", poses[decision.start], CURRENT)
                self.dome.frustum("planned", None if decision.next == decision.start else poses[decision.next], PLANNED)
                self.dome.move_arrow("planner_move", decision.start, decision.next, PLANNED)
                q_from = frame.kinematics.joints[decision.start]
                q_to = frame.kinematics.joints[decision.next]
                if self.animate and not self.playing:
                    self.robot.show_move(q_from, q_to)
                else:
                    self.robot.pose(q_from)
            else:
                self.dome.frustum("current", None if self.start is None else poses[self.start], CURRENT)
                self.dome.frustum("planned", None, PLANNED)
                self.dome.move_arrow("planner_move", None, None, PLANNED)
            truth_next = self.truth_next()
            self.dome.move_arrow("supervisor_move", self.start, truth_next, SUPERVISOR, lift=0.06)
            self.dome.select(self.selected)
            self.panels.refresh_plan()
            self.panels.refresh_inspect()
            if not self.playing:
                self.panels.refresh_labelling()

    # ------------------------------------------------------------------ weights, α, m0
    def set_weight(self, name: str, value: float, keep_sum: bool) -> None:
        """One slider moved. keep_sum: scale the other three so the four sum to 1 (the moved one
        stays as set; if the others are all 0 they share the rest equally)."""
        from planner.objective import WEIGHT_NAMES

        with self.lock:
            i = WEIGHT_NAMES.index(name)
            w = np.array(self.weights_raw, dtype=np.float64)
            w[i] = float(np.clip(value, 0.0, 1.0))
            if keep_sum:
                others = [k for k in range(4) if k != i]
                rest = 1.0 - w[i]
                total = w[others].sum()
                w[others] = w[others] * (rest / total) if total > 1e-12 else rest / 3.0
            self.weights_raw = w
            self.panels.show_weights(w)
            self.replan()
            self._paths_wake.set()

    def set_weights(self, w, client=None) -> None:
        with self.lock:
            self.weights_raw = np.asarray(w, dtype=np.float64)
            self.panels.show_weights(self.weights_raw)
            self.replan()
            self._paths_wake.set()

    def normalise_weights(self) -> None:
        weights = self.weights_used()
        if weights is not None:
            self.set_weights(weights.as_array())

    def set_m0(self, m0: int) -> None:
        with self.lock:
            self.m0 = int(m0)
            self.replan()
            self._paths_wake.set()

    def set_alphas(self, alphas) -> None:
        with self.lock:
            self.alphas = tuple(float(a) for a in alphas)
            self.panels.refresh_inspect()

    def reset_to_paper(self) -> None:
        with self.lock:
            self.alphas, self.m0 = PAPER_ALPHAS, PAPER_M0
            self.panels.show_alphas_m0(self.alphas, self.m0)
            self.set_weights(Weights.paper().as_array())

    def set_colour_mode(self, mode: str) -> None:
        with self.lock:
            self.colour_mode = mode
            self.redraw_plan()

    def fit_weights(self, client=None) -> None:
        """planner.training.fit_weights on the dataset's scenes (the static ones; the demo scene
        alone when there is no dataset), in a worker with a progress bar."""
        if sources.training_module() is None:
            self.notify(client, "Fit w from α", "planner.training is not available yet", "warning")
            return

        def run():
            progress = self._progress("weights")
            names = [n for n in self.catalog.static_names() if n != DEMO] or [DEMO]
            frames = []
            for k, name in enumerate(names):
                progress(f"scene {name} ({k + 1} of {len(names)})", 0.5 * k / len(names))
                prepared = self.cache.get((name, 0))
                if prepared is None:
                    try:
                        prepared = self._load_static(name)
                    except Exception as error:
                        self.notify(client, f"Fit: scene {name} skipped", describe_error(error), "warning")
                        continue
                frames.append(prepared.frame)
            if not frames:
                self.notify(client, "Fit w from α", "no scene could be loaded", "error")
                return
            progress("fitting w (exact, over the simplex)", 0.5)
            try:
                result = sources.fit_weights(frames, self.alphas, self.m0, progress=self._fit_progress(progress))
            except Exception as error:
                self.panels.progress("weights", "", None)
                self.notify(client, "Fit w from α failed", describe_error(error), "error")
                return
            self.panels.progress("weights", "", None)
            self.fit_result = result
            self.set_weights(result.weights.as_array())
            w = result.weights
            self.panels.show_fit(f"fitted on {len(frames)} scene(s), {result.n_pairs} pairs, α = "
                                 f"{', '.join(f'{a:g}' for a in self.alphas)}, m0 = {self.m0}: w = [{w.nocc:.3f}, "
                                 f"{w.vis:.3f}, {w.dist:.3f}, {w.jt:.3f}], residual {result.residual:.4g}")
            self.notify(client, "Fit w from α", f"w = [{w.nocc:.3f}, {w.vis:.3f}, {w.dist:.3f}, {w.jt:.3f}]", "success")

        self._spawn(run, "fit")

    def _fit_progress(self, progress):
        def report(*args):
            fraction = next((float(a) for a in args if isinstance(a, float)), None)
            message = next((str(a) for a in args if isinstance(a, str)), "fitting")
            progress(message, 0.5 + 0.5 * (fraction if fraction is not None else 0.5))

        return report

    # ------------------------------------------------------------------ inspect, clicks
    def _facet_clicked(self, view0: int, event) -> None:
        client = getattr(event, "client", None)
        try:
            if self.labelling:
                self.label_click(view0, client)
            else:
                self.inspect(view0)
        except Exception as error:
            self.notify(client, "Click", describe_error(error), "error")

    def inspect(self, view0: int | None) -> None:
        with self.lock:
            self.selected = view0
            self.dome.select(view0)
            self.panels.refresh_inspect()

    def preview(self, view0: int, prepared: sources.Prepared | None = None) -> np.ndarray:
        """What a Kinect-like camera (half resolution) sees of the cloud from view ``view0``:
        the cloud rendered from the view's camera pose (the UR10's, or look-at if unreachable)."""
        prepared = prepared or self.prepared
        scene = prepared.frame.scene
        points = scene.fused_points()
        points = points[subsample(len(points), PREVIEW_POINTS, seed=7)]
        width, height = PREVIEW_SIZE
        return render_points(points, height_colours(points, scene.mount.table_top_z), prepared.camera_poses[view0],
                             width, height, PREVIEW_F, PREVIEW_F)

    def request_preview(self, view0: int | None) -> None:
        """Render the preview of ``view0`` in the preview worker (never in a GUI callback)."""
        if view0 is None or self.prepared is None or not self.prepared.frame.scene.clouds:
            return
        key = (id(self.prepared), int(view0))
        if key == self._preview_key:
            return
        self._preview_key = key
        self._preview_request = (self.prepared, int(view0), key)
        self._preview_wake.set()

    def _preview_worker(self) -> None:
        while not self._stop.is_set():
            self._preview_wake.wait()
            self._preview_wake.clear()
            request = self._preview_request
            if request is None or self._stop.is_set():
                continue
            prepared, view0, key = request
            image = self.preview(view0, prepared)
            with self.lock:
                if self._preview_key == key:
                    self.preview_image = image
                    self.preview_view = view0
                    self.panels.show_preview(image, view0)

    # ------------------------------------------------------------------ voxel layers
    def set_voxel_mode(self, mode: str, occluders: bool) -> None:
        with self.lock:
            self.voxel_mode, self.show_occluders = mode, occluders
            self._redraw_voxels()

    def _redraw_voxels(self) -> None:
        """The voxel map of the shown frame (planner.tracking.occluder_counts with count_unseen,
        i.e. planner.voxels.label_voxels plus the seen fix-up), cropped to the dome's box, and the
        occluders the planner counted (planner.projection.project_to_views ≥ 0)."""
        from dataclasses import replace

        from planner.projection import project_to_views
        from planner.tracking import occluder_counts
        from planner.voxels import VoxelLabel, seen_voxel_indices

        frame = self.frame
        if frame is None or (self.voxel_mode == "off" and not self.show_occluders) or not frame.scene.clouds:
            self.voxels.clear()
            return
        scene, grid, dome = frame.scene, frame.grid, frame.dome
        groups: dict[str, np.ndarray] = {}
        labels = frame.labels
        if self.voxel_mode != "off" or scene.projection.count_unseen:
            if labels is None:
                full = replace(scene, projection=replace(scene.projection, count_unseen=True))
                with sources.PLANNER_LOCK:
                    _, labels = occluder_counts(full, dome, grid)
        lo = np.floor((dome.target_in_world - dome.radius - grid.origin) / grid.voxel_size).astype(int)
        hi = np.ceil((dome.target_in_world + dome.radius - grid.origin) / grid.voxel_size).astype(int) + 1
        lo, hi = np.clip(lo, 0, grid.shape), np.clip(hi, 0, grid.shape)
        if self.voxel_mode != "off":
            block = labels[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
            wanted = {"seen": VoxelLabel.SEEN, "empty": VoxelLabel.EMPTY, "unseen": VoxelLabel.UNSEEN}[self.voxel_mode]
            index = np.argwhere(block == wanted) + lo
            index = index[subsample(len(index), 150_000, seed=3)]
            groups[self.voxel_mode] = grid.voxel_centres(index)
        if self.show_occluders:
            if scene.projection.count_unseen:
                occupied = np.argwhere(labels != VoxelLabel.EMPTY)
            else:
                occupied = seen_voxel_indices(grid, scene.fused_points())
            centres = grid.voxel_centres(occupied)
            groups["occluders"] = centres[project_to_views(dome, centres, scene.projection) >= 0]
        self.voxels.draw(groups, grid.voxel_size)

    # ------------------------------------------------------------------ labelling
    def set_labeller(self, name: str, client=None) -> bool:
        """Use ``name``'s own label file (planner.labels.person_labels_path: the name is checked
        there and the file must lie in the dataset's labels folder)."""
        with self.lock:
            name = name.strip()
            if not name:
                self.labeller, self.label_path, self.label_file, self.label_error = "", None, None, None
                self.panels.refresh_labelling()
                return False
            try:
                path = sources.person_labels_path(name, self.dataset_dir)
            except InputError as error:
                self.labeller, self.label_path, self.label_file = "", None, None
                self.label_error = str(error)
                self.notify(client, "Labeller name", str(error), "error")
                self.panels.refresh_labelling()
                return False
            self.labeller, self.label_path = name, path
            self._reload_own_labels(client)
            self.truth_path = path
            self._reload_truth(client)
            self.panels.refresh_truth_options()
            self.panels.refresh_labelling()
            self.redraw_plan()
            return True

    def _reload_own_labels(self, client=None) -> None:
        try:
            self.label_file = sources.read_labels(self.label_path)
            self.label_error = None
        except InputError as error:
            self.label_file = None
            self.label_error = f"{error} — the file is kept unchanged; labelling to it is disabled until it is fixed"
            self.notify(client, "Corrupt label file", self.label_error, "error")

    def set_labelling(self, enabled: bool, client=None) -> None:
        with self.lock:
            self.labelling = bool(enabled)
            if enabled and not self.label_path:
                self.notify(client, "Labelling", "type your labeller name first (A-Z a-z 0-9 _ -)", "warning")
            self.panels.refresh_labelling()

    def label_click(self, view0: int, client=None) -> bool:
        """Record ``view0`` as the labeller's next view for the shown (scene, start), saved at
        once (planner.labels.add_label: locked, atomic), then go to the next unlabelled start."""
        with self.lock:
            if not self.label_path or self.label_error:
                self.notify(client, "Labelling", self.label_error or "type your labeller name first", "warning")
                return False
            if self.frame is None or self.start is None:
                return False
            scene = self.frame.scene.name
            start1, next1 = self.start + 1, view0 + 1
            previous = self.label_file.lookup().get((scene, start1)) if self.label_file is not None else None
            try:
                self.label_file = sources.add_label(self.label_path, scene, start1, next1, self.labeller)
            except InputError as error:
                self.label_error = f"{error} — the file is kept unchanged"
                self.notify(client, "Label not saved", str(error), "error")
                self.panels.refresh_labelling()
                return False
            self.undo_stack.append((self.label_path, scene, start1, previous))
            if self.truth_path == self.label_path:
                self.truth = self.label_file
            self.notify(client, "Label saved", f"{scene}: start {start1} → next {next1}", "success")
            self._advance_to_unlabelled(client)
            self._agreement_wake.set()
            return True

    def undo_label(self, client=None) -> bool:
        with self.lock:
            if not self.undo_stack:
                self.notify(client, "Undo", "nothing to undo", "warning")
                return False
            path, scene, start1, previous = self.undo_stack.pop()
            try:
                if previous is None:
                    result = sources.remove_label(path, scene, start1)
                else:
                    result = sources.add_label(path, scene, start1, previous, self.labeller)
            except InputError as error:
                self.notify(client, "Undo failed", str(error), "error")
                return False
            if path == self.label_path:
                self.label_file = result
            if self.truth_path == path:
                self.truth = result
            if scene == (self.frame.scene.name if self.frame is not None else None):
                self.set_start(start1 - 1, client)
            self.notify(client, "Undone", f"{scene}: start {start1}" + (f" back to {previous}" if previous else " unlabelled"))
            self.redraw_plan()
            self._agreement_wake.set()
            return True

    def label_progress(self) -> tuple[int, int, int, int, int]:
        """(labelled starts in this scene, reachable starts in this scene, labelled over the
        loaded static scenes, reachable starts over them, loaded static scenes)."""
        lookup = self.label_file.lookup() if self.label_file is not None else {}
        done = total = 0
        if self.frame is not None:
            name = self.frame.scene.name
            reachable = self.reachable_views()
            total = len(reachable)
            done = sum((name, int(v) + 1) in lookup for v in reachable)
        all_done = all_total = loaded = 0
        for scene_name in self.catalog.static_names():
            prepared = self.cache.get((scene_name, 0))
            if prepared is None:
                continue
            loaded += 1
            reachable = np.flatnonzero(prepared.frame.kinematics.reachable)
            all_total += len(reachable)
            all_done += sum((prepared.frame.scene.name, int(v) + 1) in lookup for v in reachable)
        return done, total, all_done, all_total, loaded

    def _advance_to_unlabelled(self, client=None) -> None:
        """Next reachable start of this scene without a label (after the current one, wrapping);
        if the scene is done, the first unlabelled start of the next static scene."""
        lookup = self.label_file.lookup() if self.label_file is not None else {}
        reachable = [int(v) for v in self.reachable_views()]
        name = self.frame.scene.name
        if reachable:
            i = reachable.index(self.start) if self.start in reachable else -1
            for v in reachable[i + 1:] + reachable[:i + 1]:
                if (name, v + 1) not in lookup:
                    self.set_start(v, client)
                    return
        if self.sequence is not None:
            self.notify(client, "Labelling", f"every start of {name} is labelled")
            self.redraw_plan()
            return
        statics = self.catalog.static_names()
        here = statics.index(self.scene_name) if self.scene_name in statics else -1
        for other in statics[here + 1:] + statics[:here]:
            if other in self.scene_errors:
                continue
            if not self.select_scene(other, client):
                continue
            for v in self.reachable_views():
                if (self.frame.scene.name, int(v) + 1) not in lookup:
                    self.set_start(int(v), client)
                    self.notify(client, "Labelling", f"{name} is done; on to {other}")
                    return
        self.notify(client, "Labelling", "every start of every scene is labelled", "success")
        self.redraw_plan()

    # -- ground truth (the green arrow and the agreement)
    def _pick_default_truth(self) -> None:
        files = sources.label_files(self.dataset_dir) if sources.labels_module() is not None else []
        self.truth_path = files[0] if files else None
        self._reload_truth(None)
        self.panels.refresh_truth_options()

    def set_truth(self, file_name: str, client=None) -> None:
        with self.lock:
            if file_name in ("", "(none)"):
                self.truth_path = None
            else:
                candidates = {p.name: p for p in sources.label_files(self.dataset_dir)}
                if self.label_path is not None:
                    candidates[self.label_path.name] = self.label_path
                if file_name not in candidates:
                    self.notify(client, "Compare with", f"no label file {file_name!r}", "warning")
                    return
                self.truth_path = candidates[file_name]
            self._reload_truth(client)
            self.redraw_plan()
            self._agreement_wake.set()

    def _reload_truth(self, client) -> None:
        self.truth, self.truth_error = None, None
        if self.truth_path is None:
            return
        try:
            self.truth = sources.read_labels(self.truth_path)
        except InputError as error:
            self.truth_error = f"{error} (kept unchanged)"
            self.notify(client, "Corrupt label file", self.truth_error, "error")

    def truth_next(self) -> int | None:
        """0-based label of the ground truth for the shown (scene, start), or None."""
        if self.truth is None or self.frame is None or self.start is None:
            return None
        value = self.truth.lookup().get((self.frame.scene.name, self.start + 1))
        if value is None or not 1 <= value <= self.frame.dome.n_views:
            return None
        return int(value) - 1

    def agreement(self) -> tuple[int, int, int, int]:
        """(agreeing, labels compared) for the shown scene and over every loaded scene: the
        planner's next view (planner.tracking.next_view at the current w and m0) vs the label."""
        from planner.tracking import next_view

        truth, weights = self.truth, self.weights_used()
        if truth is None or weights is None:
            return 0, 0, 0, 0
        frames = {p.frame.scene.name: p.frame for p in self.cache.values()}
        if self.frame is not None:
            frames[self.frame.scene.name] = self.frame
        here = self.frame.scene.name if self.frame is not None else None
        agree = compared = agree_here = compared_here = 0
        for label in truth.labels:
            frame = frames.get(label.scene)
            if frame is None or not 1 <= label.start <= frame.dome.n_views or not frame.kinematics.reachable[label.start - 1]:
                continue
            ours = next_view(frame, label.start - 1, weights, self.m0).next + 1
            compared += 1
            agree += ours == label.next
            if label.scene == here:
                compared_here += 1
                agree_here += ours == label.next
        return agree_here, compared_here, agree, compared

    def _agreement_worker(self) -> None:
        while not self._stop.is_set():
            self._agreement_wake.wait()
            self._agreement_wake.clear()
            if self._stop.is_set():
                return
            time.sleep(0.05)  # coalesce a burst of slider events
            self._agreement_wake.clear()
            try:
                result = self.agreement()
            except Exception as error:
                self.agreement_text = f"agreement not computed: {describe_error(error)}"
            else:
                self.agreement_text = self.panels.agreement_markdown(result)
            self.panels.show_agreement(self.agreement_text)

    # ------------------------------------------------------------------ dynamic sequence
    def _select_sequence(self, name: str, client=None) -> bool:
        started = time.perf_counter()
        try:
            sequence = self.catalog.load(name, self._progress("scene"))
            scene0 = sequence.frame(0)
            prepared = sources.prepare(scene0)
        except Exception as error:
            self.scene_errors[name] = describe_error(error)
            self.panels.progress("scene", "", None)
            self.notify(client, f"Sequence {name} could not be loaded", describe_error(error), "error")
            self._revert_scene_dropdown()
            return False
        self.panels.progress("scene", "", None)
        with self.lock:
            self._pause_playback()
            self.sequence, self.sequence_name, self.scene_name = sequence, name, name
            self.frame_index = 0
            self.light_frames = {0: sources.without_clouds(prepared)}
            self.display_clouds = {}
            self.tracks, self.paths_note = {}, ""
            starts = [s - 1 for s in sequence.starts]
            first = next((s for s in starts if 0 <= s < prepared.frame.dome.n_views and prepared.frame.kinematics.reachable[s]), None)
            self._install(prepared, redraw_workcell=True, start0=first)
            with self.quiet():
                self.panels.scene.scene.value = name
            self.panels.refresh_dynamic()
            self.panels.refresh_labelling()
        self._paths_wake.set()
        self.last_switch_ms = (time.perf_counter() - started) * 1e3
        return True

    def _planning_frame(self, k: int) -> sources.Prepared:
        """Frame k's counts (cached without clouds); computed now if the path worker has not."""
        light = self.light_frames.get(k)
        if light is None:
            scene = self.sequence.frame(k)
            light = sources.without_clouds(sources.prepare(scene))
            self.light_frames[k] = light
            self.display_clouds.setdefault(k, self.clouds.prepare(scene, PLAYBACK_POINTS))
        return light

    def _display_cloud(self, k: int) -> dict:
        display = self.display_clouds.get(k)
        if display is None:
            display = self.clouds.prepare(self.sequence.frame(k), PLAYBACK_POINTS)
            self.display_clouds[k] = display
        return display

    def show_frame(self, k: int, fast: bool = False) -> None:
        """Frame k of the sequence: its cloud, its counts, the plan from the tracked view.
        fast (playback, recording): the cached counts and thinned cloud, no disk access."""
        with self.lock:
            if self.sequence is None:
                return
            k = int(np.clip(k, 0, self.sequence.n_frames - 1))
            light = self._planning_frame(k)
            if fast:
                prepared, display = light, self._display_cloud(k)
            else:
                scene = self.sequence.frame(k)
                prepared, display = sources.Prepared(dataclasses.replace(light.frame, scene=scene), light.camera_poses), None
            self.frame_index = k
            self._install(prepared, redraw_workcell=False, display=display)
            with self.quiet():
                self.panels.dynamic.frame.value = k
            self._draw_path_markers()
            self.panels.refresh_dynamic()

    def advance(self, step: int = 1, fast: bool = False) -> None:
        """Tracking: the planned view of this frame is the current view of the next one."""
        with self.lock:
            if self.sequence is None:
                return
            if self.decision is not None:
                self.start = int(self.decision.next)
            self.show_frame((self.frame_index + step) % self.sequence.n_frames, fast)

    def jump_to_keyframe(self, key: str) -> None:
        with self.lock:
            if self.sequence is None or key not in self.sequence.keyframes:
                return
            self.show_frame(int(self.sequence.keyframes[key]))

    def track_from(self, start1: int, client=None) -> None:
        """Restart tracking at frame 0 from one of the sequence's start views (1-based)."""
        with self.lock:
            if self.sequence is None:
                return
            self.start = start1 - 1
            self.show_frame(0)

    def set_playing(self, playing: bool) -> None:
        with self.lock:
            self.playing = bool(playing) and self.sequence is not None
            self.panels.refresh_dynamic()
        if self.playing:
            self._play_wake.set()
        else:
            self.redraw_plan()

    def _pause_playback(self) -> None:
        if self.playing:
            self.playing = False
            self.panels.refresh_dynamic()

    def _playback_worker(self) -> None:
        """Plays the sequence at rate_hz × speed, or as fast as loading and planning allow
        (the measured rate is shown), tracking the planned view from frame to frame."""
        while not self._stop.is_set():
            self._play_wake.wait()
            self._play_wake.clear()
            times: list[float] = []
            while self.playing and not self._stop.is_set():
                started = time.perf_counter()
                self.advance(1, fast=True)
                sequence = self.sequence
                period = 1.0 / max(sequence.rate_hz * self.speed, 1e-3) if sequence is not None else 0.1
                time.sleep(max(0.0, period - (time.perf_counter() - started)))
                times = (times + [time.perf_counter() - started])[-15:]
                self.playback_fps = len(times) / max(sum(times), 1e-9)

    def _paths_worker(self) -> None:
        """Counts for every frame of the sequence (progress bar), then the tracked path from each
        of the sequence's starts at the current w and m0 (planner.sequence_tracking.track);
        redone when w or m0 change."""
        while not self._stop.is_set():
            self._paths_wake.wait()
            self._paths_wake.clear()
            if self._stop.is_set():
                return
            sequence = self.sequence
            if sequence is None:
                continue
            progress = self._progress("dynamic")
            for k in range(sequence.n_frames):
                if self.sequence is not sequence or self._stop.is_set():
                    break
                if k not in self.light_frames:
                    progress(f"occluder counts, frame {k + 1} of {sequence.n_frames}", k / sequence.n_frames)
                    try:
                        scene = sequence.frame(k)
                        light = sources.without_clouds(sources.prepare(scene))
                        display = self.clouds.prepare(scene, PLAYBACK_POINTS)
                    except Exception as error:
                        self.notify(None, "Sequence", f"frame {k}: {describe_error(error)}", "error")
                        break
                    self.light_frames.setdefault(k, light)
                    self.display_clouds.setdefault(k, display)
            self.panels.progress("dynamic", "", None)
            if self.sequence is not sequence or len(self.light_frames) < sequence.n_frames:
                continue
            tracking, weights, m0 = sources.sequence_tracking_module(), self.weights_used(), self.m0
            if tracking is None:
                self.paths_note = "tracked paths need planner.sequence_tracking (not available yet)"
                self.panels.refresh_dynamic()
                continue
            if weights is None:
                continue
            frames = [self.light_frames[k].frame for k in range(sequence.n_frames)]
            tracks, notes = {}, []
            for start1 in sequence.starts:
                try:
                    tracks[start1 - 1] = tracking.track(frames, start1 - 1, weights, m0)
                except (InputError, ValueError) as error:
                    notes.append(f"from {start1}: {describe_error(error)}")
            with self.lock:
                if self.sequence is sequence:
                    self.tracks = tracks
                    self.paths_note = "; ".join(notes)
                    self._draw_path_markers(redraw=True)
                    self.panels.refresh_dynamic()

    def _draw_path_markers(self, redraw: bool = False) -> None:
        """The tracked paths over the dome (redrawn when ``redraw``) with a marker each at the
        view held in the shown frame."""
        shown = bool(self.tracks) and bool(self.panels.dynamic.show_paths.value)
        if redraw or not shown:
            self.dome.draw_paths([self.tracks[s].path for s in self.tracks] if shown else [],
                                 names=[str(s + 1) for s in self.tracks])
        if shown:
            k = self.frame_index
            self.dome.move_path_markers([int(t.views[k]) if k < len(t.views) else None for t in self.tracks.values()])

    # ------------------------------------------------------------------ export
    def export_scene(self, name: str, client=None) -> list[Path]:
        """The scene as shown, seen from ``client``'s camera, as a self-contained HTML page
        (server.scene.as_html) and a .viser file (server.get_scene_serializer), into the
        exports folder."""
        html_path = sources.export_path(name, ".html", self.exports_dir)
        viser_path = sources.export_path(name, ".viser", self.exports_dir)
        with self._export_lock, self.lock:
            initial = self.server.initial_camera
            saved = (initial.position.copy(), initial.look_at.copy(), initial.up)
            camera = getattr(client, "camera", None)
            if camera is not None:  # the file opens on the exporting browser's viewpoint
                initial.position, initial.look_at, initial.up = camera.position, camera.look_at, camera.up_direction
            try:
                viser_bytes = self.server.get_scene_serializer().serialize()
                html = self.server.scene.as_html()
            finally:
                if camera is not None:  # connected clients keep their own cameras; "Reset View" is restored
                    initial.position, initial.look_at = saved[0], saved[1]
                    if saved[2] is not None:
                        initial.up = saved[2]
        sources.write_atomic(viser_path, viser_bytes)
        sources.write_atomic(html_path, html.encode("utf-8"))
        self.notify(client, "Exported", f"{html_path.name} and {viser_path.name} in {self.exports_dir}", "success")
        self.panels.show_export(f"saved `{html_path.name}` and `{viser_path.name}`")
        return [html_path, viser_path]

    def export_recording(self, name: str, client=None) -> list[Path]:
        """A recording of the dynamic playback (every frame, tracking from the current view, the
        cloud thinned as in playback) as a .viser file and a self-contained HTML page playing it."""
        if self.sequence is None:
            raise InputError("recording needs the dynamic sequence: choose it in the Scene folder first")
        html_path = sources.export_path(name, ".html", self.exports_dir)
        viser_path = sources.export_path(name, ".viser", self.exports_dir)
        with self._export_lock, self.lock:
            self._pause_playback()
            sequence = self.sequence
            n = sequence.n_frames
            progress = self._progress("export")
            animate, self.animate = self.animate, False
            try:
                self.show_frame(0, fast=True)
                serializer = self.server.get_scene_serializer()
                for i in range(n):
                    progress(f"recording frame {i + 1} of {n}", i / n)
                    serializer.insert_sleep(1.0 / sequence.rate_hz)
                    if i + 1 < n:
                        self.advance(1, fast=True)
                data = serializer.serialize()
            finally:
                self.animate = animate
                self.panels.progress("export", "", None)
        sources.write_atomic(viser_path, data)
        sources.write_atomic(html_path, embed_html(data).encode("utf-8"))
        self.notify(client, "Recorded", f"{n} frames: {html_path.name} and {viser_path.name}", "success")
        self.panels.show_export(f"recorded {n} frames: `{html_path.name}`, `{viser_path.name}`")
        return [html_path, viser_path]


def embed_html(viser_bytes: bytes, dark_mode: bool = False) -> str:
    """A self-contained page of Viser's bundled client playing ``viser_bytes`` (a .viser
    recording), as `viser.infra.StateSerializer.as_html` does for a serializer."""
    import base64

    client_html = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_text()
    data = base64.b64encode(viser_bytes).decode("ascii")
    inject = (f'<script>window.__VISER_EMBED_DATA__="{data}";'
              f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};</script>")
    head_end = client_html.index("</head>")
    return client_html[:head_end] + inject + client_html[head_end:]


def serve(dataset_dir: Path | None = None, host: str = "127.0.0.1", port: int = 8080) -> int:
    """`dnbv serve`: start the app, print its URL, run until Ctrl-C."""
    studio = Studio(dataset_dir=dataset_dir, host=host, port=port)
    print(f"DNBV Studio: {studio.url}", flush=True)
    if not is_loopback(host):
        print(f"dnbv serve: warning: listening on {host}, reachable from other machines; the app has no "
              "authentication (anyone who can connect can label and export)", file=sys.stderr, flush=True)
    if studio.catalog.status:
        print(f"dnbv serve: {studio.catalog.status}", file=sys.stderr, flush=True)
    studio.launch(wait=False)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        studio.stop()
    return 0
