"""The GUI: folders Scene, Weights, Dynamic, Inspect, Labelling, Export.

Each control calls one `Studio` method (dnbv_viz.app); the refresh_* methods show the
studio's state (text, plots, options). No planning happens here: the texts are formatted
from planner results (Decision, Frame, LabelFile). GUI state added through ``server.gui`` is
shared by every connected browser, so two people see the same scene, plan and progress;
notifications go to the one who acted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dnbv_viz import sources
from dnbv_viz.sources import describe_error
from planner.errors import InputError
from planner.objective import WEIGHT_NAMES

WEIGHT_LABELS = {"nocc": "w_nocc", "vis": "w_vis", "dist": "w_dist", "jt": "w_jt"}
ALPHA_LABELS = ("α_s", "α_d", "α_θ")
COLOUR_MODES = ("state", "p_total", "occluders")
VOXEL_MODES = ("off", "seen", "unseen", "empty")
KEYFRAMES = ("a", "b", "c", "d", "e")
NO_TRUTH = "(none)"
PREVIEW_W, PREVIEW_H = 256, 212  # px, as dnbv_viz.app.PREVIEW_SIZE


@dataclass(repr=False)
class SceneFolder:
    scene: object = None
    scene_step: object = None
    start: object = None
    start_step: object = None
    status: object = None
    progress: object = None
    progress_text: object = None
    point_size: object = None
    max_points: object = None
    robot: object = None
    robot_meshes: object = None
    labels: object = None
    colour: object = None
    voxels: object = None
    occluders: object = None
    animate: object = None
    sensor_folder: object = None
    sensors: dict = field(default_factory=dict)


@dataclass(repr=False)
class WeightsFolder:
    sliders: dict = field(default_factory=dict)
    keep_sum: object = None
    normalise: object = None
    used: object = None
    alphas: list = field(default_factory=list)
    m0: object = None
    fit: object = None
    progress: object = None
    progress_text: object = None
    fit_result: object = None
    reset: object = None


@dataclass(repr=False)
class DynamicFolder:
    status: object = None
    play: object = None
    frame: object = None
    keyframes: object = None
    speed: object = None
    track_from: object = None
    show_paths: object = None
    progress: object = None
    progress_text: object = None
    legend: object = None


@dataclass(repr=False)
class InspectFolder:
    details: object = None
    plot: object = None
    preview: object = None
    preview_caption: object = None
    make_start: object = None


@dataclass(repr=False)
class LabellingFolder:
    labeller: object = None
    mode: object = None
    progress: object = None
    undo: object = None
    truth: object = None
    agreement: object = None
    status: object = None


@dataclass(repr=False)
class ExportFolder:
    name: object = None
    save: object = None
    record: object = None
    progress: object = None
    progress_text: object = None
    result: object = None


def _set(handle, name: str, value) -> None:
    """Set a GUI property only when it changes (every assignment is a message to each client)."""
    if getattr(handle, name) != value:
        setattr(handle, name, value)


class Panels:
    def __init__(self, studio):
        self.studio = studio
        gui = studio.server.gui
        # No share button: it opens a public tunnel, which a local labelling tool must not offer.
        gui.configure_theme(control_width="large", show_share_button=False)
        self.gui = gui
        self._start_options: tuple | None = None
        self._sensor_names: tuple | None = None
        self.scene = self._scene_folder(gui)
        self.weights = self._weights_folder(gui)
        self.dynamic = self._dynamic_folder(gui)
        self.inspect = self._inspect_folder(gui)
        self.labelling = self._labelling_folder(gui)
        self.export = self._export_folder(gui)
        self._show_used(studio.weights_raw)
        self.refresh_scene()

    # ------------------------------------------------------------------ wiring helper
    def _on(self, handle, action, title: str, click: bool = False):
        """Call ``action(event)`` when the handle changes (not for values set quietly by the
        server); errors become a notification to the client who acted."""
        studio = self.studio

        def handler(event) -> None:
            if studio.is_quiet:
                return
            try:
                action(event)
            except InputError as error:
                studio.notify(event.client, title, str(error), "error")
            except Exception as error:
                studio.notify(event.client, title, describe_error(error), "error")

        (handle.on_click if click else handle.on_update)(handler)
        return handle

    def _progress_pair(self, gui):
        bar = gui.add_progress_bar(0.0, visible=False, animated=True)
        text = gui.add_markdown("", visible=False)
        return bar, text

    def progress(self, panel: str, message: str, fraction: float | None) -> None:
        """Show (fraction in [0, 1]) or hide (fraction None) a folder's progress bar."""
        folder = {"scene": self.scene, "weights": self.weights, "dynamic": self.dynamic, "export": self.export}[panel]
        if fraction is None:
            folder.progress.visible = False
            folder.progress_text.visible = False
            return
        folder.progress.value = float(np.clip(100.0 * fraction, 0.0, 100.0))
        folder.progress.visible = True
        folder.progress_text.content = f"<small>{message}</small>" if message else ""
        folder.progress_text.visible = bool(message)

    # ------------------------------------------------------------------ Scene
    def _scene_folder(self, gui) -> SceneFolder:
        s, studio = SceneFolder(), self.studio
        names = studio.catalog.names
        with gui.add_folder("Scene", expand_by_default=True):
            s.status = gui.add_markdown("loading …")
            s.progress, s.progress_text = self._progress_pair(gui)
            s.scene = self._on(gui.add_dropdown("scene", names, initial_value=names[0],
                                                hint="the dataset's 8 scenes, the dynamic sequence, the built-in demo"),
                               lambda e: studio.select_scene(s.scene.value, e.client), "Scene")
            s.scene_step = self._on(gui.add_button_group("scene ", ("◀ previous", "next ▶")),
                                    lambda e: studio.step_scene(-1 if s.scene_step.value.startswith("◀") else 1, e.client),
                                    "Scene", click=True)
            s.start = self._on(gui.add_dropdown("start view", ("–",), hint="the current view s_t (1-based, reachable views)"),
                               lambda e: s.start.value.isdigit() and studio.set_start(int(s.start.value) - 1, e.client),
                               "Start view")
            s.start_step = self._on(gui.add_button_group("start ", ("◀ previous", "next ▶", "go to planned")),
                                    self._start_step, "Start view", click=True)
            with gui.add_folder("Layers", expand_by_default=False):
                s.point_size = self._on(gui.add_slider("point size (m)", min=0.001, max=0.02, step=0.001,
                                                       initial_value=studio.clouds.point_size),
                                        lambda e: studio.clouds.set_point_size(s.point_size.value), "Point size")
                s.max_points = self._on(gui.add_slider("points shown", min=10_000, max=400_000, step=10_000,
                                                       initial_value=studio.clouds.max_points),
                                        self._set_max_points, "Points shown")
                s.colour = self._on(gui.add_dropdown("dome colour", COLOUR_MODES, initial_value="state",
                                                     hint="state: occluded purple, free yellow, unreachable grey (Fig. 6)"),
                                    lambda e: studio.set_colour_mode(s.colour.value), "Dome colour")
                s.labels = self._on(gui.add_checkbox("view indices", True),
                                    lambda e: studio.dome.set_labels_visible(s.labels.value), "View indices")
                s.robot = self._on(gui.add_checkbox("UR10", True), lambda e: studio.robot.set_visible(s.robot.value), "UR10")
                s.robot_meshes = self._on(gui.add_dropdown("UR10 meshes", studio.robot.MESHES, initial_value=studio.robot.meshes,
                                                           hint="light: collision meshes (fast without a GPU); detailed: visual meshes"),
                                          lambda e: studio.robot.set_meshes(s.robot_meshes.value), "UR10 meshes")
                s.animate = self._on(gui.add_checkbox("animate the move", studio.animate), self._set_animate, "Animate")
                s.voxels = self._on(gui.add_dropdown("voxel map", VOXEL_MODES, initial_value="off",
                                                     hint="voxels of one label inside the dome's box"),
                                    lambda e: studio.set_voxel_mode(s.voxels.value, s.occluders.value), "Voxel map")
                s.occluders = self._on(gui.add_checkbox("occluding voxels", False,
                                                        hint="the voxels projected onto the dome (the counts m_i)"),
                                       lambda e: studio.set_voxel_mode(s.voxels.value, s.occluders.value), "Occluders")
                s.sensor_folder = gui.add_folder("sensors", expand_by_default=True)
        return s

    def _start_step(self, event) -> None:
        value = self.scene.start_step.value
        if value.startswith("◀"):
            self.studio.step_start(-1, event.client)
        elif value.startswith("next"):
            self.studio.step_start(1, event.client)
        else:
            self.studio.go_to_planned(event.client)

    def _set_max_points(self, event) -> None:
        studio = self.studio
        with studio.lock:
            studio.clouds.max_points = int(self.scene.max_points.value)
            if studio.prepared is not None and studio.frame.scene.clouds:
                studio.clouds.show(studio._static_display(studio.prepared))

    def _set_animate(self, event) -> None:
        studio = self.studio
        with studio.lock:
            studio.animate = bool(self.scene.animate.value)
            studio.robot.loop = studio.animate
            studio.redraw_plan()

    def set_start_options(self, reachable, start0) -> None:
        options = tuple(str(int(v) + 1) for v in reachable) or ("–",)
        with self.studio.quiet():
            if options != self._start_options:
                self.scene.start.options = options
                self._start_options = options
            value = str(start0 + 1) if start0 is not None else options[0]
            if self.scene.start.value != value:
                self.scene.start.value = value

    def refresh_scene_layers(self, scene) -> None:
        """One checkbox per sensor (clouds and frustums), rebuilt when the sensors change."""
        keys = tuple(c.sensor or f"cloud{k + 1}" for k, c in enumerate(scene.clouds))
        names = tuple(dict.fromkeys(keys + tuple(s.name for s in scene.sensors)))
        if names == self._sensor_names:
            return
        self._sensor_names = names
        for handle in self.scene.sensors.values():
            handle.remove()
        self.scene.sensors = {}
        studio = self.studio
        with self.scene.sensor_folder:
            for name in names:
                box = self.gui.add_checkbox(name, name not in studio.clouds.hidden, hint="this sensor's cloud and frustum")

                def toggle(event, name=name, box=box):
                    with studio.lock:
                        studio.clouds.set_visible(name, box.value)
                        studio.workcell.set_sensor_visible(name, box.value)

                self._on(box, toggle, f"Sensor {name}")
                self.scene.sensors[name] = box

    def refresh_scene(self) -> None:
        """The status line: the catalogue's state and per-scene load errors."""
        studio = self.studio
        lines = []
        if studio.catalog.status:
            lines.append(f"⚠ {studio.catalog.status}")
        for name, error in studio.scene_errors.items():
            lines.append(f"⚠ **{name}**: {error}")
        self._catalog_lines = lines
        self.refresh_plan()

    def refresh_plan(self) -> None:
        studio = self.studio
        frame, decision = studio.frame, studio.decision
        lines = list(getattr(self, "_catalog_lines", []))
        if frame is None:
            lines.insert(0, "loading …")
        else:
            kin = frame.kinematics
            n = frame.dome.n_views
            title = frame.scene.name
            if studio.sequence is not None:
                title = f"{studio.sequence_name} · frame {studio.frame_index} of {studio.sequence.n_frames - 1}"
            head = f"**{title}** — {n} views, {int(kin.reachable.sum())} reachable"
            if decision is not None:
                head += f", {int(decision.occluded.sum())} occluded (m0 = {decision.m0})"
            lines.insert(0, head)
            if decision is not None:
                s, t = decision.start, decision.next
                if s == t:
                    move = "stay"
                else:
                    cm = frame.geodesic[s, t] * frame.dome.radius * 100
                    joint = kin.joint_distance_from(s)[t]
                    move = f"move {cm:.1f} cm on the dome, {joint:.2f} rad in joint space"
                lines.insert(1, f"start **{s + 1}** → next **{t + 1}** ({move})")
                if decision.all_occluded:
                    lines.insert(2, "⚠ every reachable view is occluded: the best of the bad")
                truth = studio.truth_next()
                if truth is not None:
                    verdict = "agrees" if truth == t else "differs"
                    lines.insert(2, f"label ({studio.truth_path.name}): next **{truth + 1}** — planner {verdict}")
            elif studio.plan_error:
                lines.insert(1, f"⚠ not planned: {studio.plan_error}")
        self.scene.status.content = "  \n".join(lines)

    # ------------------------------------------------------------------ Weights
    def _weights_folder(self, gui) -> WeightsFolder:
        w, studio = WeightsFolder(), self.studio
        values = dict(zip(WEIGHT_NAMES, studio.weights_raw))
        with gui.add_folder("Weights", expand_by_default=True):
            for name in WEIGHT_NAMES:
                slider = gui.add_slider(WEIGHT_LABELS[name], min=0.0, max=1.0, step=0.001, initial_value=float(values[name]))

                def moved(event, name=name, slider=slider):
                    studio.set_weight(name, float(slider.value), bool(w.keep_sum.value))

                w.sliders[name] = self._on(slider, moved, f"Weight {WEIGHT_LABELS[name]}")
            w.keep_sum = gui.add_checkbox("keep Σw = 1", True, hint="moving one weight rescales the other three")
            w.normalise = self._on(gui.add_button("normalise to 1"), lambda e: studio.normalise_weights(), "Normalise",
                                   click=True)
            w.used = gui.add_markdown("")
            for k, label in enumerate(ALPHA_LABELS):
                slider = gui.add_slider(label, min=0.1, max=3.0, step=0.05, initial_value=float(studio.alphas[k]),
                                        hint="scoring function P̃ of the training (sec. 6.1)")
                w.alphas.append(self._on(slider, lambda e: studio.set_alphas([a.value for a in w.alphas]), label))
            w.m0 = self._on(gui.add_slider("m0", min=1, max=30, step=1, initial_value=studio.m0,
                                           hint="a view is occluded when m_i ≥ m0 voxels (eq. 7)"),
                            lambda e: studio.set_m0(int(w.m0.value)), "m0")
            w.fit = self._on(gui.add_button("fit w from α", hint="planner.training.fit_weights on the dataset's scenes"),
                             lambda e: studio.fit_weights(e.client), "Fit", click=True)
            w.progress, w.progress_text = self._progress_pair(gui)
            w.fit_result = gui.add_markdown("")
            w.reset = self._on(gui.add_button("reset to paper values"), lambda e: studio.reset_to_paper(), "Reset",
                               click=True)
        return w

    def show_weights(self, raw) -> None:
        with self.studio.quiet():
            for name, value in zip(WEIGHT_NAMES, raw):
                self.weights.sliders[name].value = float(np.clip(round(float(value), 3), 0.0, 1.0))
        self._show_used(raw)

    def _show_used(self, raw) -> None:
        handle = getattr(getattr(self, "weights", None), "used", None)
        if handle is None:
            return
        used = self.studio.weights_used()
        total = float(np.sum(raw))
        if used is None:
            handle.content = "⚠ the weights sum to 0: nothing to plan with"
            return
        text = "planner uses w = [" + ", ".join(f"{v:.3f}" for v in used.as_array()) + "]"
        if abs(total - 1.0) > 1e-9:
            text += f" (sliders ÷ Σ = {total:.3f}; the argmax is the same)"
        handle.content = f"<small>{text}</small>"

    def show_alphas_m0(self, alphas, m0) -> None:
        with self.studio.quiet():
            for handle, value in zip(self.weights.alphas, alphas):
                handle.value = float(value)
            self.weights.m0.value = int(m0)

    def show_fit(self, text: str) -> None:
        self.weights.fit_result.content = f"<small>{text}</small>"

    # ------------------------------------------------------------------ Dynamic
    def _dynamic_folder(self, gui) -> DynamicFolder:
        d, studio = DynamicFolder(), self.studio
        with gui.add_folder("Dynamic", expand_by_default=False):
            d.status = gui.add_markdown("choose **dynamic** in the Scene folder")
            d.play = self._on(gui.add_button("▶ play", disabled=True),
                              lambda e: studio.set_playing(not studio.playing), "Play", click=True)
            d.frame = self._on(gui.add_slider("frame", min=0, max=1, step=1, initial_value=0, disabled=True),
                               lambda e: studio.show_frame(int(d.frame.value)), "Frame")
            d.keyframes = self._on(gui.add_button_group("keyframe", KEYFRAMES, visible=False),
                                   lambda e: studio.jump_to_keyframe(d.keyframes.value), "Keyframe", click=True)
            d.speed = self._on(gui.add_slider("speed (× 30 Hz)", min=0.1, max=2.0, step=0.1, initial_value=1.0),
                               lambda e: setattr(studio, "speed", float(d.speed.value)), "Speed")
            d.track_from = self._on(gui.add_button_group("track from", ("–",), visible=False),
                                    lambda e: d.track_from.value.isdigit() and studio.track_from(int(d.track_from.value), e.client),
                                    "Track from", click=True)
            d.show_paths = self._on(gui.add_checkbox("tracked paths (Fig. 7f)", True),
                                    lambda e: self._toggle_paths(), "Paths")
            d.progress, d.progress_text = self._progress_pair(gui)
            d.legend = gui.add_markdown("")
        return d

    def _toggle_paths(self) -> None:
        with self.studio.lock:
            self.studio._draw_path_markers(redraw=True)

    def refresh_dynamic(self) -> None:
        studio, d = self.studio, self.dynamic
        sequence = studio.sequence
        active = sequence is not None
        _set(d.play, "disabled", not active)
        _set(d.keyframes, "visible", active)
        _set(d.track_from, "visible", active)
        _set(d.frame, "disabled", not active)
        _set(d.play, "label", "❚❚ pause" if studio.playing else "▶ play")
        if not active:
            d.status.content = "choose **dynamic** in the Scene folder" + (
                "" if sources.datasets_module() is not None else " (datasets not built)")
            d.legend.content = ""
            return
        with studio.quiet():
            if d.frame.max != sequence.n_frames - 1:
                d.frame.max = max(1, sequence.n_frames - 1)
            starts = tuple(str(s) for s in sequence.starts)
            if d.track_from.options != starts:
                d.track_from.options = starts
            keys = tuple(k for k in KEYFRAMES if k in sequence.keyframes) or KEYFRAMES
            if d.keyframes.options != keys:
                d.keyframes.options = keys
        key_at = [k for k, v in sequence.keyframes.items() if v == studio.frame_index]
        fps = f", playing at {studio.playback_fps:.1f} fps" if studio.playing and math.isfinite(studio.playback_fps) else ""
        keyframes = ", ".join(f"{k} = {v}" for k, v in sorted(sequence.keyframes.items()))
        _set(d.status, "content", f"frame **{studio.frame_index}** of {sequence.n_frames - 1}"
             + (f" (keyframe **{key_at[0]}**)" if key_at else "") + f" · {sequence.rate_hz:g} Hz{fps}  \n"
             + f"keyframes: {keyframes}")
        if studio.tracks:
            from dnbv_viz.layers import PATH_COLOURS

            rows = []
            for k, (start, track) in enumerate(studio.tracks.items()):
                r, g, b = PATH_COLOURS[k % len(PATH_COLOURS)]
                now = int(track.views[min(studio.frame_index, len(track.views) - 1)]) + 1
                rows.append(f"<span style='color:rgb({r},{g},{b})'>■</span> from {start + 1}: {track.jumps} jumps, "
                            f"{track.distance_cm:.0f} cm, {int(track.occluded.sum())} occluded frames; now at {now}")
            if studio.paths_note:
                rows.append(f"⚠ {studio.paths_note}")
            _set(d.legend, "content", "<small>" + "<br>".join(rows) + "</small>")
        else:
            _set(d.legend, "content", f"<small>{studio.paths_note or 'tracked paths: computing …'}</small>")

    # ------------------------------------------------------------------ Inspect
    def _inspect_folder(self, gui) -> InspectFolder:
        i, studio = InspectFolder(), self.studio
        with gui.add_folder("Inspect", expand_by_default=False):
            i.details = gui.add_markdown("click a facet of the dome")
            series = [
                {"label": "view"},
                {"label": "P_total", "stroke": "black", "width": 2, "points": {"show": True, "size": 4}},
                {"label": "w·P_nocc", "stroke": "#8434aa", "width": 1},
                {"label": "w·P_vis", "stroke": "#1e6eff", "width": 1},
                {"label": "w·P_dist", "stroke": "#e08000", "width": 1},
                {"label": "w·P_jt", "stroke": "#19aa46", "width": 1},
            ]
            self._with_prescribed = sources.training_module() is not None
            if self._with_prescribed:
                series.append({"label": "P̃ (α)", "stroke": "#e02323", "width": 1, "dash": (4, 3), "scale": "p"})
            empty = tuple(np.zeros(2) for _ in series)
            axes = [{"label": "view"}, {"scale": "y", "label": "P"}]
            scales = {"x": {"time": False, "auto": True}, "y": {"auto": True}}
            if self._with_prescribed:
                axes.append({"scale": "p", "side": 1, "label": "P̃", "grid": {"show": False}})
                scales["p"] = {"auto": True}
            i.plot = gui.add_uplot(empty, tuple(series), title="P over the views from the start",
                                   scales=scales, axes=tuple(axes), legend={"show": True}, aspect=1.4)
            i.preview = gui.add_image(np.full((PREVIEW_H, PREVIEW_W, 3), 255, np.uint8), label="camera preview",
                                      format="jpeg", jpeg_quality=85)
            i.make_start = self._on(gui.add_button("make this the start view", disabled=True),
                                    lambda e: studio.selected is not None and studio.set_start(studio.selected, e.client),
                                    "Start view", click=True)
        return i

    def refresh_inspect(self) -> None:
        studio, i = self.studio, self.inspect
        frame, decision = studio.frame, studio.decision
        if frame is None:
            return
        n = frame.dome.n_views
        x = np.arange(1, n + 1, dtype=np.float64)
        if decision is not None:
            terms, w = decision.terms, decision.weights
            data = [x, terms.p_total, w.nocc * terms.p_nocc, w.vis * terms.p_vis, w.dist * terms.p_dist, w.jt * terms.p_jt]
            if self._with_prescribed:
                try:
                    column = sources.prescribed_column(frame, studio.alphas, studio.m0, decision.start)
                except Exception:
                    column = None
                # NaN (unreachable views) would break uPlot's scale: drawn as 0, like P_total there
                data.append(np.zeros(n) if column is None else np.nan_to_num(np.asarray(column, dtype=np.float64)))
            i.plot.data = tuple(np.asarray(a, dtype=np.float64) for a in data)
            i.plot.title = f"P over the views from start {decision.start + 1} (next {decision.next + 1})"
        view = studio.selected
        i.make_start.disabled = view is None or not bool(frame.kinematics.reachable[view])
        if view is None:
            i.details.content = "click a facet of the dome (outside labelling mode) to inspect it"
        else:
            i.details.content = self.view_markdown(view)
        self._refresh_preview(view if view is not None else studio.start)

    def view_markdown(self, view: int) -> str:
        studio = self.studio
        frame, decision = studio.frame, studio.decision
        kin, dome = frame.kinematics, frame.dome
        reachable = bool(kin.reachable[view])
        counts = decision.occluders if decision is not None else frame.occluders
        rows = [f"**view {view + 1}** — " + ("reachable" if reachable else f"unreachable ({kin.reasons[view]})"),
                "| | |", "|---|---|",
                f"| m_i (occluders) | {int(counts[view])}" + (" — occluded" if decision is not None and decision.occluded[view] else "") + " |",
                f"| θ (to the normal) | {math.degrees(dome.theta[view]):.1f}° |"]
        if studio.start is not None:
            s = studio.start
            rows.append(f"| geodesic from {s + 1} | {math.degrees(frame.geodesic[s, view]):.1f}° = "
                        f"{frame.geodesic[s, view] * dome.radius * 100:.1f} cm |")
            jd = kin.joint_distance_from(s)[view]
            rows.append(f"| joint distance from {s + 1} | " + (f"{jd:.3f} rad" if np.isfinite(jd) else "—") + " |")
        if decision is not None:
            t = decision.terms
            for label, values in (("P_nocc", t.p_nocc), ("P_vis", t.p_vis), ("P_dist", t.p_dist), ("P_jt", t.p_jt)):
                rows.append(f"| {label} | {values[view]:.4f} |")
            ranking = list(decision.ranking())
            rank = f" (rank {ranking.index(view) + 1} of {len(ranking)})" if view in ranking else ""
            rows.append(f"| **P_total** | **{t.p_total[view]:.4f}**{rank} |")
        return "\n".join(rows)

    def _refresh_preview(self, view: int | None) -> None:
        if not self.studio.playing:
            self.studio.request_preview(view)

    def show_preview(self, image: np.ndarray, view: int) -> None:
        self.inspect.preview.image = image
        self.inspect.preview.label = f"camera preview from view {view + 1} (the cloud seen by a Kinect-like camera there)"

    # ------------------------------------------------------------------ Labelling
    def _labelling_folder(self, gui) -> LabellingFolder:
        l, studio = LabellingFolder(), self.studio
        with gui.add_folder("Labelling", expand_by_default=False):
            l.status = gui.add_markdown("")
            l.labeller = self._on(gui.add_text("labeller", "", hint="your name: 1-64 of A-Z a-z 0-9 _ -"),
                                  lambda e: studio.set_labeller(l.labeller.value, e.client), "Labeller")
            l.mode = self._on(gui.add_checkbox("labelling mode", False,
                                               hint="a click on a facet records it as your next view for this start"),
                              lambda e: studio.set_labelling(l.mode.value, e.client), "Labelling mode")
            l.progress = gui.add_markdown("")
            l.undo = self._on(gui.add_button("undo last label"), lambda e: studio.undo_label(e.client), "Undo",
                              click=True)
            l.truth = self._on(gui.add_dropdown("compare with", (NO_TRUTH,), initial_value=NO_TRUTH,
                                                hint="the label file drawn as the green arrow and scored against"),
                               lambda e: studio.set_truth(l.truth.value, e.client), "Compare with")
            l.agreement = gui.add_markdown("")
        return l

    def refresh_truth_options(self) -> None:
        studio = self.studio
        names = [p.name for p in sources.label_files(studio.dataset_dir)] if sources.labels_module() is not None else []
        if studio.label_path is not None and studio.label_path.name not in names:
            names.append(studio.label_path.name)
        options = tuple(names) + (NO_TRUTH,)
        with studio.quiet():
            if self.labelling.truth.options != options:
                self.labelling.truth.options = options
            value = studio.truth_path.name if studio.truth_path is not None else NO_TRUTH
            if self.labelling.truth.value != value:
                self.labelling.truth.value = value

    def refresh_labelling(self) -> None:
        studio, l = self.studio, self.labelling
        notes = []
        if sources.labels_module() is None:
            notes.append("⚠ planner.labels is not available yet: labelling is off")
        if studio.label_error:
            notes.append(f"⚠ {studio.label_error}")
        if studio.truth_error:
            notes.append(f"⚠ {studio.truth_error}")
        if studio.labelling:
            notes.append("**labelling mode**: click the facet you would move to from the blue start view")
        l.status.content = "  \n".join(notes)
        if not studio.label_path:
            l.progress.content = "<small>no labeller yet</small>"
            return
        done, total, all_done, all_total, loaded = studio.label_progress()
        scenes = len(studio.catalog.static_names())
        name = studio.frame.scene.name if studio.frame is not None else "–"
        l.progress.content = (f"file `{studio.label_path.name}`  \n{name}: **{done} of {total}** starts labelled  \n"
                              f"all scenes: **{all_done} of {all_total}**"
                              + (f" ({loaded} of {scenes} scenes loaded)" if loaded < scenes else ""))

    def agreement_markdown(self, result) -> str:
        agree_here, compared_here, agree, compared = result
        studio = self.studio
        if studio.truth is None:
            return "<small>no label file to compare with</small>"
        name = studio.frame.scene.name if studio.frame is not None else "–"

        def pct(a, b):
            return f"{a} of {b} ({100.0 * a / b:.1f} %)" if b else "no label yet"

        return (f"<small>planner vs `{studio.truth_path.name}` (current w, m0):  \n{name}: {pct(agree_here, compared_here)}"
                f"  \nloaded scenes: {pct(agree, compared)}</small>")

    def show_agreement(self, text: str) -> None:
        self.labelling.agreement.content = text

    # ------------------------------------------------------------------ Export
    def _export_folder(self, gui) -> ExportFolder:
        x, studio = ExportFolder(), self.studio
        with gui.add_folder("Export", expand_by_default=False):
            x.name = gui.add_text("name", "dnbv-scene", hint="file name in static/exports/: 1-64 of A-Z a-z 0-9 _ -")
            x.save = self._on(gui.add_button("save scene (.html + .viser)"),
                              lambda e: studio.export_scene(x.name.value, e.client), "Export", click=True)
            x.record = self._on(gui.add_button("record playback (.html + .viser)",
                                               hint="the dynamic sequence, tracked from the current view"),
                                lambda e: studio.export_recording(x.name.value, e.client), "Record", click=True)
            x.progress, x.progress_text = self._progress_pair(gui)
            x.result = gui.add_markdown("<small>self-contained files that open offline in a browser</small>")
        return x

    def show_export(self, text: str) -> None:
        self.export.result.content = f"<small>{text}</small>"

