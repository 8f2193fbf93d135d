"""The 3D view of one session: the layers, redrawn from the state's topics inside one atomic
message group. It decides nothing: every colour, arrow and pose comes from the snapshot."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from dnbv_viz.controllers.labelling import disagreement_moves, truth_next
from dnbv_viz.layers import (
    CURRENT,
    LABELLER,
    PLANNED,
    SUPERVISOR,
    CloudLayer,
    DomeLayer,
    PeopleLayer,
    RobotLayer,
    VoxelLayer,
    WorkcellLayer,
    facet_colours,
)
from dnbv_viz.render import Clouds
from dnbv_viz.state import AppState, Store

TOPICS = ("shown", "display", "selection", "labelling", "playback")


def workcell_key(scene) -> tuple:
    """What the workcell layer draws of a scene: redrawn only when this changes."""
    return (
        tuple(np.round(scene.target_in_world, 6)),
        tuple(scene.workcell_min),
        tuple(scene.workcell_max),
        scene.mount.key(),
        tuple((s.name, s.transform_sensor_to_world.tobytes(), s.width, s.height, s.fy) for s in scene.sensors),
    )


def framing(dome) -> tuple[np.ndarray, np.ndarray]:
    """(eye, look-at), world: the dome and the target seen from the −y side, between its two
    sensors, from above the rim."""
    target, up = dome.target_in_world, dome.normal_in_world
    return target + np.array([0.3, -1.6, 0.0]) + 1.3 * up, target + 0.2 * up


def paths_shown(state: AppState) -> bool:
    """The tracked paths and the policy's camera path are drawn: a sequence is shown, its paths
    are on, and no blind labelling (the paths are the planner's choices)."""
    return state.shown.sequence is not None and state.playback.show_paths and not state.labelling.hides_choices


class SceneView:
    """target: the server (every browser sees it) or one client. on_click(view0): a facet was
    clicked. The view keeps no reference to any controller."""

    def __init__(
        self,
        target: viser.ViserServer | viser.ClientHandle,
        store: Store,
        on_click: Callable[[int, object], None] | None = None,
        robot_thread: bool = True,
    ):
        self.target = target
        self.store = store
        scene = target.scene
        self.workcell = WorkcellLayer(scene)
        self.clouds = CloudLayer(scene)
        self.dome = DomeLayer(scene, on_click or (lambda view0, event: None))
        self.voxels = VoxelLayer(scene)
        self.people = PeopleLayer(scene)
        self._people_key: tuple | None = None
        self.robot = RobotLayer(target, meshes=store.snapshot().display.robot_meshes, animator=robot_thread)
        self._workcell_key: tuple | None = None
        self._cloud_key: tuple | None = None
        self._static_clouds: tuple[object, int, Clouds] | None = None  # (prepared, points, clouds)
        self._paths_key: tuple | None = None
        self._policy_key: tuple | None = None
        store.subscribe(TOPICS, self.redraw)

    def stop(self) -> None:
        self.robot.stop()

    # ------------------------------------------------------------------ camera
    def set_camera(self, client: viser.ClientHandle | None, eye, look_at) -> None:
        """Move ``client``'s camera (None: the initial camera of new browsers)."""
        camera = client.camera if client is not None else None
        if camera is not None:
            camera.position, camera.look_at, camera.up_direction = tuple(eye), tuple(look_at), (0.0, 0.0, 1.0)
        elif isinstance(self.target, viser.ViserServer):
            initial = self.target.initial_camera
            initial.position, initial.look_at, initial.up = tuple(eye), tuple(look_at), (0.0, 0.0, 1.0)

    def top_down(self, client: viser.ClientHandle | None) -> None:
        """Look straight down on the dome (labelling sees every facet at once)."""
        frame = self.store.snapshot().shown.frame
        if frame is not None:
            dome = frame.dome
            eye = dome.target_in_world + (dome.radius * 2.6) * dome.normal_in_world + np.array([0.0, -0.01, 0.0])
            self.set_camera(client, eye, dome.target_in_world)

    def frame_all(self, client: viser.ClientHandle | None) -> None:
        frame = self.store.snapshot().shown.frame
        if frame is not None:
            self.set_camera(client, *framing(frame.dome))

    # ------------------------------------------------------------------ redraw
    def redraw(self, state: AppState, changed: frozenset[str]) -> None:
        frame = state.shown.frame
        if frame is None:
            return
        with self.target.atomic():
            if changed & {"shown", "display"}:
                self._draw_frame(state)
            if changed & {"display"}:
                self._apply_display(state)
            if changed & {"shown", "selection"}:
                self.voxels.draw(dict(state.selection.voxels), frame.grid.voxel_size)
            self._draw_plan(state)
            if changed & {"shown", "playback", "labelling"}:  # labelling: blind hides the paths
                self._draw_paths(state)

    def _draw_frame(self, state: AppState) -> None:
        frame, prepared = state.shown.frame, state.shown.prepared
        assert frame is not None
        if not self.dome.same_geometry(frame.dome):
            self.dome.build(frame.dome)
            self.dome.set_labels_visible(state.display.show_labels)
        key = workcell_key(frame.scene)
        if key != self._workcell_key:
            self.workcell.draw(frame.scene)
            self.robot.set_mount(frame.scene.mount.transform_base_to_world)
            self.frame_all(self.target if isinstance(self.target, viser.ClientHandle) else None)
            self._workcell_key = key
        clouds = state.shown.display_clouds
        if clouds is None and frame.scene.clouds:
            clouds = self._thinned(prepared, state.display.max_points)
        elif clouds is None:  # a frame without clouds (a cached sequence's): none of the frame before stays
            clouds = {}
        clouds = dict(clouds)
        cloud_key = (id(clouds), state.display.point_size, state.display.hidden_sensors)
        if clouds is not None and cloud_key != self._cloud_key:
            self.clouds.point_size = state.display.point_size
            self.clouds.hidden = set(state.display.hidden_sensors)
            self.clouds.show(clouds)
            self._cloud_key = cloud_key
        self._draw_people(state)

    def _draw_people(self, state: AppState) -> None:
        """The shown frame's recorded people as their capsules (a sequence that has them)."""
        sequence, k = state.shown.sequence, state.shown.frame_index
        people = getattr(sequence, "people", None)
        key = (id(sequence), k) if callable(people) else None
        if key != self._people_key:
            self.people.draw(people(k) if callable(people) else ())
            self._people_key = key

    def _thinned(self, prepared, max_points: int) -> Clouds:
        """The static frame's clouds thinned for drawing, kept for the frame shown."""
        cached = self._static_clouds
        if cached is not None and cached[0] is prepared and cached[1] == max_points:
            return cached[2]
        clouds = self.clouds.prepare(prepared.frame.scene, max_points)
        self._static_clouds = (prepared, max_points, clouds)
        return clouds

    def _apply_display(self, state: AppState) -> None:
        display = state.display
        self.dome.set_labels_visible(display.show_labels)
        self.robot.set_meshes(display.robot_meshes)
        self.robot.loop = display.animate
        for name in self.workcell.sensor_nodes:
            self.workcell.set_sensor_visible(name, name not in display.hidden_sensors)

    def _draw_plan(self, state: AppState) -> None:
        """Dome colours, the current and planned frustums, the arrows and the arm."""
        frame, decision, poses = state.shown.frame, state.shown.decision, state.shown.prepared.camera_poses
        assert frame is not None
        labelling = state.labelling.enabled
        blind = state.labelling.hides_choices
        view = state.shown.view
        if decision is not None:  # P_total's colours show the argmax: blind labelling sees the states only
            mode = "state" if blind and state.display.colour_mode == "p_total" else state.display.colour_mode
            self.dome.recolour(facet_colours(decision, frame.kinematics, mode))
        self.dome.frustum("current", None if view is None else poses[view], CURRENT)
        planned = None if decision is None or blind or decision.next == decision.start else poses[decision.next]
        self.dome.frustum("planned", planned, PLANNED)
        self.dome.move_arrow(
            "planner_move",
            None if blind or decision is None else decision.start,
            None if decision is None else decision.next,
            PLANNED,
        )
        self.dome.move_arrow("supervisor_move", None if blind else view, truth_next(state), SUPERVISOR, lift=0.06)
        if state.labelling.show_disagreements and not blind:
            moves = disagreement_moves(state)
            self.dome.draw_moves("disagree_own", [(s, a) for s, a, _ in moves], LABELLER, lift=0.05)
            self.dome.draw_moves("disagree_truth", [(s, b) for s, _, b in moves], SUPERVISOR, lift=0.07)
        else:
            self.dome.draw_moves("disagree_own", [], LABELLER)
            self.dome.draw_moves("disagree_truth", [], SUPERVISOR)
        self.dome.select(state.selection.view)
        # In labelling mode the arm is hidden: it would catch clicks meant for the facets behind it.
        self.robot.set_visible(state.display.show_robot and not labelling)
        if view is not None:
            q_from = frame.kinematics.joints[view]
            if decision is not None and state.display.animate and not state.playback.playing and not blind:
                self.robot.show_move(q_from, frame.kinematics.joints[decision.next])
            else:
                self.robot.pose(q_from)

    def _draw_paths(self, state: AppState) -> None:
        """The tracked paths over the dome (as Fig. 7f) and a marker each at the view it holds in
        the shown frame."""
        tracks = state.playback.tracks if paths_shown(state) else {}
        key = (id(state.playback.tracks), bool(tracks))
        if key != self._paths_key:
            self.dome.draw_paths([t.path for t in tracks.values()], names=[str(s + 1) for s in tracks])
            self._paths_key = key
        if tracks:
            k = state.shown.frame_index
            self.dome.move_path_markers([int(t.path[k]) if k < len(t.path) else None for t in tracks.values()])
        self._draw_policy_path(state)

    def _draw_policy_path(self, state: AppState) -> None:
        """The chosen policy's camera path (the arm in real time) and where the camera is now."""
        playback = state.playback
        shown = paths_shown(state)
        run = playback.policy_runs.get(playback.policy) if shown else None
        key = (id(run), shown)
        if key != self._policy_key:
            if run is None:
                self.dome.draw_camera_path(None, None)
            else:
                self.dome.draw_camera_path(run.camera_positions_in_world, run.occluded)
            self._policy_key = key
        if run is not None:
            self.dome.move_camera_marker(state.shown.frame_index)
