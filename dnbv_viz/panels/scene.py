"""The Scene folder: scene and start view, the camera, the layers and the colour key."""

from __future__ import annotations

import viser

from dnbv_viz.controllers.display import COLOUR_MODES, ROBOT_MESHES, DisplayController
from dnbv_viz.controllers.inspect import VOXEL_MODES, InspectController
from dnbv_viz.controllers.labelling import truth_next
from dnbv_viz.controllers.planning import PlanningController, reachable_views
from dnbv_viz.layers import LEGEND
from dnbv_viz.panels.common import Binder, ProgressBar, fixed_height, set_prop
from dnbv_viz.scene_view import SceneView
from dnbv_viz.state import AppState, Store

STATUS_LINES = 4
NO_START: tuple[str, ...] = ("–",)  # the start dropdown's options before a frame is shown


def swatch(colour, text: str) -> str:
    r, g, b = colour
    return (
        f"<span style='display:inline-block;width:0.9em;height:0.9em;background:rgb({r},{g},{b});"
        f"border:1px solid #555;vertical-align:middle'></span> {text}"
    )


def status_html(state: AppState) -> str:
    """The status lines: what is shown, the plan from the held view, the catalogue's problems."""
    shown, lines = state.shown, []
    frame, decision = shown.frame, shown.decision
    blind = state.labelling.hides_choices
    if frame is None:
        lines.append("loading …")
    else:
        kin, n = frame.kinematics, frame.dome.n_views
        title = state.inputs.scene or frame.scene.name
        if shown.sequence is not None:
            title = f"{title} · frame {shown.frame_index} of {shown.sequence.n_frames - 1}"
        head = f"<b>{title}</b> — {n} views, {int(kin.reachable.sum())} reachable"
        if decision is not None:
            head += f", {int(decision.occluded.sum())} occluded (m0 = {decision.m0})"
        lines.append(head)
        if decision is not None and blind:
            lines.append(f"start <b>{decision.start + 1}</b> — blind labelling: the planner's choice is hidden")
        elif decision is not None:
            s, t = decision.start, decision.next
            if s == t:
                move = "stay"
            else:
                cm = frame.geodesic[s, t] * frame.dome.radius * 100
                move = f"move {cm:.1f} cm on the dome, {kin.joint_distance_from(s)[t]:.2f} rad in joint space"
            held = (
                f" (tracked from {state.inputs.start + 1})"
                if shown.sequence is not None and state.inputs.start is not None
                else ""
            )
            lines.append(f"start <b>{s + 1}</b>{held} → next <b>{t + 1}</b> ({move})")
            if decision.all_occluded:
                lines.append("⚠ every reachable view is occluded: the best of the bad")
            label = truth_next(state)
            if label is not None and state.labelling.truth_path is not None:
                verdict = "agrees" if label == t else "differs"
                lines.append(f"label ({state.labelling.truth_path.name}): next <b>{label + 1}</b> — planner {verdict}")
        elif shown.plan_error:
            lines.append(f"⚠ not planned: {shown.plan_error}")
    if state.status.catalog:
        lines.append(f"⚠ {state.status.catalog}")
    for name, error in state.status.scene_errors.items():
        lines.append(f"⚠ <b>{name}</b>: {error}")
    return "<br>".join(lines)


class ScenePanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        binder: Binder,
        store: Store,
        names: list[str],
        planning: PlanningController,
        display: DisplayController,
        inspect: InspectController,
        view: SceneView,
    ):
        self.gui, self.binder, self.store = gui, binder, store
        self._display_ctl = display
        initial = store.snapshot().display
        with gui.add_folder("Scene", expand_by_default=True):
            self.status = gui.add_html(fixed_height("loading …", STATUS_LINES))
            self.progress = ProgressBar(gui, "scene")
            self.scene = binder.on_update(
                gui.add_dropdown(
                    "scene",
                    names,
                    initial_value=names[0],
                    hint="the dataset's 8 scenes, the dynamic sequence, the recorded people's sequences (mocap-…, "
                    "where their caches are built), the built-in demo",
                ),
                lambda e: planning.select_scene(self.scene.value),
                "Scene",
            )
            self.scene_step = binder.on_click(
                gui.add_button_group("scene ", ("◀ previous", "next ▶")),
                lambda e: planning.step_scene(-1 if "previous" in self.scene_step.value else 1),
                "Scene",
            )
            self.start = binder.on_update(
                gui.add_dropdown(
                    "start view",
                    NO_START,
                    hint="the current view s_t (1-based, reachable views; in a sequence, the view held at frame 0)",
                ),
                lambda e: self.start.value.isdigit() and planning.set_start(int(self.start.value) - 1),
                "Start view",
            )
            self.start_step = binder.on_click(
                gui.add_button_group("start ", ("◀ previous", "next ▶", "go to planned")),
                lambda e: self._start_step(planning),
                "Start view",
            )
            self.camera = binder.on_click(
                gui.add_button_group("camera", ("frame the dome", "top-down")),
                lambda e: self._camera(view, e.client),
                "Camera",
            )
            with gui.add_folder("Layers", expand_by_default=False):
                self.point_size = binder.on_update(
                    gui.add_slider("point size (m)", min=0.001, max=0.02, step=0.001, initial_value=initial.point_size),
                    lambda e: display.set_point_size(self.point_size.value),
                    "Point size",
                )
                self.max_points = binder.on_update(
                    gui.add_slider(
                        "points shown", min=10_000, max=400_000, step=10_000, initial_value=initial.max_points
                    ),
                    lambda e: display.set_max_points(int(self.max_points.value)),
                    "Points shown",
                )
                self.colour = binder.on_update(
                    gui.add_dropdown(
                        "dome colour",
                        COLOUR_MODES,
                        initial_value=initial.colour_mode,
                        hint="state: occluded purple, free yellow, unreachable grey (Fig. 6); p_total and "
                        "occluders (m_i): low slate → high brown",
                    ),
                    lambda e: display.set_colour_mode(self.colour.value),
                    "Dome colour",
                )
                self.labels = binder.on_update(
                    gui.add_checkbox("view indices", initial.show_labels),
                    lambda e: display.set_labels_visible(self.labels.value),
                    "View indices",
                )
                self.robot = binder.on_update(
                    gui.add_checkbox("UR10", initial.show_robot),
                    lambda e: display.set_robot_visible(self.robot.value),
                    "UR10",
                )
                self.robot_meshes = binder.on_update(
                    gui.add_dropdown(
                        "UR10 meshes",
                        ROBOT_MESHES,
                        initial_value=initial.robot_meshes,
                        hint="light: collision meshes (fast without a GPU); detailed: visual meshes",
                    ),
                    lambda e: display.set_robot_meshes(self.robot_meshes.value),
                    "UR10 meshes",
                )
                self.animate = binder.on_update(
                    gui.add_checkbox("animate the move", initial.animate),
                    lambda e: display.set_animate(self.animate.value),
                    "Animate",
                )
                self.voxels = binder.on_update(
                    gui.add_dropdown(
                        "voxel map", VOXEL_MODES, initial_value="off", hint="voxels of one label inside the dome's box"
                    ),
                    lambda e: inspect.set_voxel_mode(self.voxels.value, self.occluders.value),
                    "Voxel map",
                )
                self.occluders = binder.on_update(
                    gui.add_checkbox(
                        "occluding voxels", False, hint="the voxels projected onto the dome (the counts m_i)"
                    ),
                    lambda e: inspect.set_voxel_mode(self.voxels.value, self.occluders.value),
                    "Occluders",
                )
                # Never empty: Viser's folder expands its collapse when its first child arrives, and
                # inside the closed Layers folder that expansion measures 0 px, so the checkboxes
                # added later stayed hidden until the folder was closed and opened again.
                with gui.add_folder("sensors", expand_by_default=True) as self.sensor_folder:
                    gui.add_markdown("<small>each sensor's cloud and frustum</small>")
                self.sensors: dict[str, viser.GuiCheckboxHandle] = {}
                with gui.add_folder("colour key", expand_by_default=False):
                    self.legend = gui.add_html(
                        "<small>"
                        + "<br>".join(swatch(c, t) for c, t in LEGEND)
                        + "<br>cloud: height above the table, dark umber (low) → tan (high), no colour of the dome"
                        + "<br>tracked paths: one colour per start (Dynamic folder)</small>"
                    )
        self._start_options: tuple[str, ...] = ()
        self._sensor_names: tuple[str, ...] = ()
        store.subscribe(("inputs", "shown", "status", "labelling"), self.render)

    def _start_step(self, planning: PlanningController) -> None:
        value = self.start_step.value
        if "previous" in value:
            planning.step_start(-1)
        elif "next" in value:
            planning.step_start(1)
        else:
            planning.go_to_planned()

    def _camera(self, view: SceneView, client) -> None:
        (view.top_down if self.camera.value == "top-down" else view.frame_all)(client)

    def render(self, state: AppState, changed: frozenset[str]) -> None:
        set_prop(self.status, "content", fixed_height(status_html(state), STATUS_LINES))
        self.progress.render(state)
        with self.binder.quiet():
            if state.inputs.scene is not None:
                set_prop(self.scene, "value", state.inputs.scene)
            options = tuple(str(v + 1) for v in reachable_views(state.shown.prepared)) or ("–",)
            if options != self._start_options:
                self.start.options = options
                self._start_options = options
            value = str(state.inputs.start + 1) if state.inputs.start is not None else options[0]
            set_prop(self.start, "value", value)
        if state.shown.frame is not None:
            self._render_sensors(state)

    def _render_sensors(self, state: AppState) -> None:
        """One checkbox per sensor (cloud and frustum), rebuilt when the sensors change."""
        frame = state.shown.frame
        if frame is None:
            return
        scene = frame.scene
        keys = tuple(c.sensor or f"cloud{k + 1}" for k, c in enumerate(scene.clouds))
        names = tuple(dict.fromkeys(keys + tuple(s.name for s in scene.sensors)))
        if not names or names == self._sensor_names:
            return
        self._sensor_names = names
        for handle in self.sensors.values():
            handle.remove()
        self.sensors = {}
        with self.sensor_folder:
            for name in names:
                box = self.gui.add_checkbox(
                    name, name not in state.display.hidden_sensors, hint="this sensor's cloud and frustum"
                )
                self.binder.on_update(
                    box,
                    lambda e, name=name, box=box: self._display_ctl.set_sensor_visible(name, box.value),
                    f"Sensor {name}",
                )
                self.sensors[name] = box
