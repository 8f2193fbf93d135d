"""Scene layers: what the app draws, from planner objects, and nothing it decides.

Every layer takes planner results (a Scene, a Dome, a Decision, ViewKinematics, ...) and turns
them into Viser scene nodes; the app decides when to call them. View indices are 0-based here
(rows of the planner's arrays) and 1-based in every text a person reads.

Colours of the dome follow the paper's Fig. 6: occluded views purple, free views yellow,
unreachable views grey (unreachable wins over occluded: the arm cannot go there either way).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from dnbv_viz.render import Clouds, capsule_mesh, ramp, thin_clouds
from planner.core.dome import Dome

FREE = (250, 212, 45)
OCCLUDED = (132, 52, 170)
UNREACHABLE = (160, 160, 160)
CURRENT = (30, 110, 255)
PLANNED = (225, 35, 35)
SUPERVISOR = (25, 170, 70)
TARGET = (255, 255, 255)
LABELLER = (0, 170, 220)  # this labeller's own labels, drawn against the compared file's (SUPERVISOR)
SELECTED_EDGE = (20, 20, 20)
PATH_COLOURS = ((255, 140, 0), (0, 180, 200), (220, 0, 180), (90, 90, 255), (120, 180, 0))
PERSON = (200, 120, 110)  # a recorded person's capsules: ≥ 25 ΔE from every dome colour (tests/app/test_app.py)
VOXEL_COLOURS = {"seen": (40, 90, 220), "empty": (170, 220, 255), "unseen": (90, 90, 90), "occluders": (25, 25, 25)}

#: What each colour means, for the colour key (dnbv_viz.panels.scene).
LEGEND = (
    (FREE, "free view (m_i < m0)"),
    (OCCLUDED, "occluded view (m_i ≥ m0, eq. 7)"),
    (UNREACHABLE, "unreachable view"),
    (CURRENT, "current view s_t: frustum"),
    (PLANNED, "planner's next view s_t+1: frustum and arrow"),
    (SUPERVISOR, "label of the compared file: arrow"),
    (LABELLER, "your own label (disagreements): arrow"),
    (TARGET, "the target (◎)"),
    (PERSON, "a recorded person: the capsules the sensors saw (mocap sequences)"),
)

FACET_OPACITY = 0.55
FACET_SHRINK = 0.94  # facets drawn slightly smaller than their triangle so the edges show
ARROW_LIFT = 0.035  # m above the dome for arrows and paths
LABEL_LIFT = 0.006  # m above a facet's plane for its index


def wxyz_of(rotation: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(np.asarray(rotation, dtype=np.float64)).wxyz


# ---------------------------------------------------------------- colours


def facet_colours(decision, kinematics, mode: str = "state") -> np.ndarray:
    """(N, 3) uint8 facet colours. mode "state": Fig. 6 (occluded / free / unreachable);
    "p_total": P_total on the ramp (unreachable grey); "occluders": m_i on the ramp."""
    n = len(kinematics.reachable)
    colours = np.empty((n, 3), dtype=np.uint8)
    if mode == "state":
        colours[:] = FREE
        colours[decision.occluded] = OCCLUDED
    elif mode == "p_total":
        p = decision.terms.p_total
        colours[:] = ramp(p, 0.0, max(float(p.max()), 1e-12))
    elif mode == "occluders":
        m = decision.occluders.astype(np.float64)
        colours[:] = ramp(m, 0.0, max(float(m.max()), float(decision.m0)))
    else:
        raise ValueError(f"colour mode {mode!r}: expected state, p_total or occluders")
    colours[~np.asarray(kinematics.reachable)] = UNREACHABLE
    return colours


# ---------------------------------------------------------------- workcell: table, target, sensors


class WorkcellLayer:
    """The table, the target, the workcell bounds and the four sensors as frustums."""

    def __init__(self, scene: viser.SceneApi):
        self.scene = scene
        self.nodes: list = []
        self.sensor_nodes: dict[str, list] = {}

    def clear(self) -> None:
        for node in self.nodes:
            node.remove()
        self.nodes, self.sensor_nodes = [], {}

    def draw(self, scene) -> None:
        self.clear()
        s = self.scene
        mount = scene.mount
        half_x, half_y = mount.table_half_extents_xy
        table = mount.transform_table_to_world  # the arm's table box, below the scene's table plane
        thickness = 0.05
        self.nodes.append(
            s.add_box(
                "/workcell/table",
                color=(205, 185, 150),
                dimensions=(2 * half_x, 2 * half_y, thickness),
                position=tuple(table[:3, 3] - 0.5 * thickness * table[:3, 2]),
                wxyz=wxyz_of(table[:3, :3]),
                cast_shadow=False,
                receive_shadow=0.3,
            )
        )
        self.nodes.append(
            s.add_icosphere(
                "/workcell/target", radius=0.015, color=TARGET, position=tuple(scene.target_in_world), cast_shadow=False
            )
        )
        # A label is drawn over the 3D view: the target stays visible inside the cloud.
        self.nodes.append(
            s.add_label(
                "/workcell/target_label",
                "◎ target",
                position=tuple(scene.target_in_world),
                anchor="center-center",
                font_screen_scale=0.9,
            )
        )
        self.nodes.append(
            s.add_line_segments(
                "/workcell/bounds",
                box_edges(scene.workcell_min, scene.workcell_max),
                colors=(120, 120, 120),
                thickness=1.5,
                thickness_units="screen",
            )
        )
        for sensor in scene.sensors:
            pose = sensor.transform_sensor_to_world
            fov = 2.0 * math.atan(sensor.height / (2.0 * sensor.fy))
            frustum = s.add_camera_frustum(
                f"/workcell/sensors/{sensor.name}",
                fov=fov,
                aspect=sensor.width / sensor.height,
                scale=0.12,
                color=(60, 60, 60),
                wxyz=wxyz_of(pose[:3, :3]),
                position=pose[:3, 3],
                thickness=2.0,
                thickness_units="screen",
            )
            label = s.add_label(
                f"/workcell/sensor_labels/{sensor.name}",
                sensor.name,
                position=pose[:3, 3] + [0, 0, 0.06],
                anchor="bottom-center",
                font_screen_scale=0.8,
            )
            self.nodes += [frustum, label]
            self.sensor_nodes[sensor.name] = [frustum, label]

    def set_sensor_visible(self, name: str, visible: bool) -> None:
        for node in self.sensor_nodes.get(name, []):
            node.visible = visible


def box_edges(lo, hi) -> np.ndarray:
    """(12, 2, 3) edges of the axis-aligned box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in pairs])


# ---------------------------------------------------------------- clouds


class CloudLayer:
    """The fused cloud, one node per sensor (so each can be toggled), coloured by height."""

    def __init__(self, scene: viser.SceneApi):
        self.scene = scene
        self.nodes: dict[str, viser.PointCloudHandle] = {}
        self.point_size = 0.006
        self.max_points = 200_000
        self.hidden: set[str] = set()

    def clear(self) -> None:
        for node in self.nodes.values():
            node.remove()
        self.nodes = {}

    def prepare(self, scene, max_points: int | None = None) -> Clouds:
        """The scene's clouds thinned to ``max_points`` (default ``self.max_points``) for drawing."""
        return thin_clouds(scene, self.max_points if max_points is None else max_points)

    def show(self, clouds: Clouds) -> int:
        """Send prepared clouds (one node per key, replaced in place); returns the points sent."""
        sent = 0
        for key, (points, colours) in clouds.items():
            self.nodes[key] = self.scene.add_point_cloud(
                f"/cloud/{key}",
                points,
                colours,
                point_size=self.point_size,
                point_shape="circle",
                visible=key not in self.hidden,
            )
            sent += len(points)
        for key in list(self.nodes):
            if key not in clouds:
                self.nodes.pop(key).remove()
        return sent

    def draw(self, scene, max_points: int | None = None) -> int:
        """(Re)draw the clouds of ``scene``; returns the number of points sent."""
        return self.show(self.prepare(scene, max_points))

    def set_point_size(self, size: float) -> None:
        self.point_size = float(size)
        for node in self.nodes.values():
            node.point_size = self.point_size

    def set_visible(self, key: str, visible: bool) -> None:
        (self.hidden.discard if visible else self.hidden.add)(key)
        if key in self.nodes:
            self.nodes[key].visible = visible


# ---------------------------------------------------------------- recorded people


class PeopleLayer:
    """The recorded people of a sequence frame as the capsules it was rendered with (one mesh
    per person, replaced each frame; `planner.io.mocap_benchmark.CachedSequence.people`)."""

    def __init__(self, scene: viser.SceneApi):
        self.scene = scene
        self.nodes: list[viser.MeshHandle] = []

    def clear(self) -> None:
        for node in self.nodes:
            node.remove()
        self.nodes = []

    def draw(self, people) -> None:
        """``people``: per person (starts (C, 3), ends (C, 3), radii (C,), names), or () for none."""
        nodes = []
        for i, (starts, ends, radii, _names) in enumerate(people):
            vertices, faces = capsule_mesh(starts, ends, radii)
            nodes.append(
                self.scene.add_mesh_simple(
                    f"/people/{i + 1}",
                    vertices,
                    faces,
                    color=PERSON,
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                )
            )
        for node in self.nodes[len(nodes) :]:
            node.remove()
        self.nodes = nodes


# ---------------------------------------------------------------- the dome


def arc(centre: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float, n: int = 16) -> np.ndarray:
    """(n, 3) points on the great circle from direction a to direction b (unit vectors)."""
    omega = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    t = np.linspace(0.0, 1.0, n)[:, None]
    if omega < 1e-9:
        directions = np.repeat(a[None], n, axis=0)
    else:
        directions = (np.sin((1 - t) * omega) * a + np.sin(t * omega) * b) / math.sin(omega)
    return centre + radius * directions


class DomeLayer:
    """The view dome: one clickable mesh per facet (Viser reports no face index, so each facet
    is its own node with its own on_click), index labels, the current and planned views as
    camera frustums, the move as an arrow (planner red, supervisor green), tracked paths."""

    def __init__(self, scene: viser.SceneApi, on_click):
        self.scene = scene
        self.on_click = on_click  # on_click(view0, event)
        self.facets: list[viser.MeshHandle] = []
        self.labels: list[viser.LabelHandle] = []
        self.colours: list[tuple | None] = []
        self._dome: Dome | None = None
        self.show_labels = True
        self.nodes: dict[str, Any] = {}  # viser scene-node handles by role
        self.path_nodes: list = []
        self.path_markers: dict[int, Any] = {}
        self.shown: dict[str, Any] = {}  # what each frustum / arrow / outline shows now
        self._camera_path: np.ndarray | None = None  # the drawn policy path's points (K, 3)

    @property
    def dome(self) -> Dome:
        """The dome the facets were built for (`build` first)."""
        if self._dome is None:
            raise RuntimeError("DomeLayer.build(dome) has not been called")
        return self._dome

    # -- building ------------------------------------------------------------------------
    def build(self, dome) -> None:
        """Create the facet nodes of ``dome`` (once per dome geometry)."""
        self.clear()
        self._dome = dome
        s = self.scene
        for i, triangle in enumerate(dome.triangles_in_world):
            centroid = triangle.mean(axis=0)
            vertices = centroid + FACET_SHRINK * (triangle - centroid)
            facet = s.add_mesh_simple(
                f"/dome/facets/{i + 1}",
                vertices.astype(np.float32),
                np.array([[0, 1, 2]]),
                color=FREE,
                opacity=FACET_OPACITY,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
                flat_shading=True,
            )
            facet.on_click(self._click_handler(i))
            self.facets.append(facet)
            self.colours.append(None)
            # On the facet itself (6 mm above its plane) and hidden behind nearer facets: a label
            # neither overlaps the labels of the far side of the dome nor sits over a neighbour,
            # so a click on a label picks its own facet.
            label_position = centroid + LABEL_LIFT * dome.directions[i]
            self.labels.append(
                s.add_label(
                    f"/dome/labels/{i + 1}",
                    str(i + 1),
                    position=label_position,
                    anchor="center-center",
                    font_screen_scale=0.75,
                    depth_test=True,
                    visible=self.show_labels,
                )
            )
        self.nodes["edges"] = s.add_line_segments(
            "/dome/edges", self._edges(dome), colors=(90, 90, 90), thickness=1.0, thickness_units="screen"
        )

    def _click_handler(self, view0: int):
        def handler(event) -> None:
            self.on_click(view0, event)

        return handler

    @staticmethod
    def _edges(dome) -> np.ndarray:
        t = dome.triangles_in_world
        return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])

    def same_geometry(self, dome) -> bool:
        d = self._dome
        return (
            d is not None and d.n_views == dome.n_views and np.allclose(d.triangles_in_world, dome.triangles_in_world)
        )

    def clear(self) -> None:
        for node in (
            self.facets + self.labels + list(self.nodes.values()) + self.path_nodes + list(self.path_markers.values())
        ):
            node.remove()
        self.facets, self.labels, self.colours, self.nodes, self.path_nodes, self.path_markers = [], [], [], {}, [], {}
        self.shown = {}
        self._dome = None

    # -- per plan ------------------------------------------------------------------------
    def recolour(self, colours: np.ndarray) -> int:
        """Set each facet's colour; only changed facets are sent. Returns how many changed."""
        changed = 0
        for i, colour in enumerate(map(tuple, np.asarray(colours, dtype=np.uint8).tolist())):
            if self.colours[i] != colour:
                self.facets[i].color = colour
                self.colours[i] = colour
                changed += 1
        return changed

    def set_labels_visible(self, visible: bool) -> None:
        if visible == self.show_labels and all(label.visible == visible for label in self.labels):
            return
        self.show_labels = visible
        for label in self.labels:
            label.visible = visible

    def frustum(self, key: str, pose: np.ndarray | None, colour, scale: float = 0.07) -> None:
        """A camera frustum at ``pose`` (world ← camera), or hidden when pose is None."""
        node = self.nodes.get(key)
        if pose is None:
            if node is not None:
                node.visible = False
            return
        if node is None:
            node = self.scene.add_camera_frustum(
                f"/dome/{key}",
                fov=math.radians(60.0),
                aspect=512 / 424,
                scale=scale,
                color=colour,
                thickness=3.0,
                thickness_units="screen",
                variant="filled",
            )
            self.nodes[key] = node
        elif node.visible and self.shown.get(key) is not None and np.array_equal(self.shown[key], pose):
            return  # unchanged: send nothing
        node.wxyz = wxyz_of(pose[:3, :3])
        node.position = pose[:3, 3]
        node.visible = True
        self.shown[key] = np.array(pose)

    def move_arrow(self, key: str, start0: int | None, end0: int | None, colour, lift: float = ARROW_LIFT) -> None:
        """An arc over the dome from view ``start0`` to ``end0`` with an arrow head; hidden if
        either is None or they are the same view (a stay)."""
        body, head = self.nodes.get(f"{key}_body"), self.nodes.get(f"{key}_head")
        if start0 is None or end0 is None or start0 == end0:
            for node in (body, head):
                if node is not None:
                    node.visible = False
            return
        if body is not None and body.visible and self.shown.get(key) == (start0, end0):
            return  # unchanged: send nothing
        self.shown[key] = (start0, end0)
        d = self.dome
        points = arc(d.target_in_world, d.directions[start0], d.directions[end0], d.radius + lift, n=24)
        segments = np.stack([points[:-4], points[1:-3]], axis=1)
        tip = np.stack([points[-4], points[-1]])[None]
        if body is None:
            body = self.scene.add_line_segments(
                f"/dome/{key}_body", segments, colors=colour, thickness=5.0, thickness_units="screen"
            )
            head = self.scene.add_arrows(
                f"/dome/{key}_head", tip, colors=colour, shaft_radius=0.006, head_radius=0.02, head_length=0.04
            )
            self.nodes[f"{key}_body"], self.nodes[f"{key}_head"] = body, head
        else:
            assert head is not None  # created with the body
            body.points = segments.astype(np.float32)
            head.points = tip.astype(np.float32)
        body.visible = head.visible = True

    def draw_moves(self, key: str, moves: list[tuple[int, int]], colour, lift: float = ARROW_LIFT) -> None:
        """Many moves (start, end), 0-based, as arcs over the dome in one node (hidden if none)."""
        node = self.nodes.pop(key, None)
        if node is not None:
            node.remove()
        d = self.dome
        segments = []
        for a, b in moves:
            if a == b:
                continue
            points = arc(d.target_in_world, d.directions[a], d.directions[b], d.radius + lift, n=12)
            segments.append(np.stack([points[:-1], points[1:]], axis=1))
        if segments:
            self.nodes[key] = self.scene.add_line_segments(
                f"/dome/{key}", np.concatenate(segments), colors=colour, thickness=3.0, thickness_units="screen"
            )

    def select(self, view0: int | None) -> None:
        """Outline the inspected facet (None: no outline)."""
        node = self.nodes.get("selected")
        if view0 is None:
            if node is not None:
                node.visible = False
            return
        if node is not None and node.visible and self.shown.get("selected") == view0:
            return
        self.shown["selected"] = view0
        t = self.dome.triangles_in_world[view0]
        lifted = self.dome.target_in_world + (t - self.dome.target_in_world) * (1 + 0.01 / self.dome.radius)
        segments = np.stack([lifted, np.roll(lifted, -1, axis=0)], axis=1)
        if node is None:
            node = self.scene.add_line_segments(
                "/dome/selected", segments, colors=SELECTED_EDGE, thickness=4.0, thickness_units="screen"
            )
            self.nodes["selected"] = node
        else:
            node.points = segments.astype(np.float32)
        node.visible = True

    def draw_paths(self, paths: list[list[int]], names: list[str] | None = None) -> None:
        """Tracked paths (lists of 0-based views over time) as polylines over the dome (as the
        paper's Fig. 7f), each in its own colour and height, a small ball at its start."""
        for node in self.path_nodes + list(self.path_markers.values()):
            node.remove()
        self.path_nodes, self.path_markers = [], {}
        d = self.dome
        for k, path in enumerate(paths):
            colour = PATH_COLOURS[k % len(PATH_COLOURS)]
            lift = self._path_lift(k)
            views = [v for i, v in enumerate(path) if i == 0 or v != path[i - 1]]
            segments = []
            for a, b in zip(views[:-1], views[1:], strict=False):
                points = arc(d.target_in_world, d.directions[a], d.directions[b], d.radius + lift, n=8)
                segments.append(np.stack([points[:-1], points[1:]], axis=1))
            name = names[k] if names else str(k + 1)
            if segments:
                self.path_nodes.append(
                    self.scene.add_line_segments(
                        f"/dome/paths/{name}",
                        np.concatenate(segments),
                        colors=colour,
                        thickness=4.0,
                        thickness_units="screen",
                    )
                )
            first = d.target_in_world + (d.radius + lift) * d.directions[views[0]]
            self.path_nodes.append(
                self.scene.add_icosphere(
                    f"/dome/paths/{name}_start", radius=0.012, color=colour, position=first, cast_shadow=False
                )
            )
            self.path_markers[k] = self.scene.add_icosphere(
                f"/dome/paths/{name}_now", radius=0.02, color=colour, position=first, cast_shadow=False, visible=False
            )

    @staticmethod
    def _path_lift(k: int) -> float:
        return ARROW_LIFT + 0.012 * (k + 1)

    def draw_camera_path(self, positions_in_world: np.ndarray | None, occluded: np.ndarray | None) -> None:
        """A policy's camera path (K, 3) world m, at rest on the views and through the air in
        transit (FK), red where the target is occluded in the camera, white elsewhere; None: none."""
        for key in ("camera_path", "camera_now"):
            node = self.nodes.pop(key, None)
            if node is not None:
                node.remove()
        if positions_in_world is None or occluded is None or len(positions_in_world) < 2:
            return
        points = np.asarray(positions_in_world, dtype=np.float64)
        d = self.dome
        lifted = d.target_in_world + (points - d.target_in_world) * (1 + ARROW_LIFT / d.radius)
        segments = np.stack([lifted[:-1], lifted[1:]], axis=1)
        colours = np.where(np.asarray(occluded[1:], bool)[:, None], [[214, 39, 40]], [[255, 255, 255]])
        self.nodes["camera_path"] = self.scene.add_line_segments(
            "/dome/policy_path",
            segments.astype(np.float32),
            colors=np.repeat(colours[:, None, :], 2, axis=1).astype(np.uint8),
            thickness=5.0,
            thickness_units="screen",
        )
        self.nodes["camera_now"] = self.scene.add_icosphere(
            "/dome/policy_path_now", radius=0.022, color=(255, 255, 255), position=lifted[0], cast_shadow=False
        )
        self._camera_path = lifted

    def move_camera_marker(self, k: int) -> None:
        """Put the policy path's marker where the camera is at frame k."""
        node, path = self.nodes.get("camera_now"), self._camera_path
        if node is not None and path is not None and len(path):
            node.position = path[min(max(int(k), 0), len(path) - 1)]

    def move_path_markers(self, views: list[int | None]) -> None:
        """Put path k's marker on view ``views[k]`` (the view held in the shown frame)."""
        d = self.dome
        for k, view in enumerate(views):
            marker = self.path_markers.get(k)
            if marker is None:
                continue
            if view is None:
                marker.visible = False
                continue
            marker.position = d.target_in_world + (d.radius + self._path_lift(k)) * d.directions[view]
            marker.visible = True


# ---------------------------------------------------------------- voxels


class VoxelLayer:
    """Voxel centres of the map (seen / empty / unseen) and the occluders counted onto the
    dome, as square points one voxel wide."""

    def __init__(self, scene: viser.SceneApi):
        self.scene = scene
        self.nodes: dict[str, viser.PointCloudHandle] = {}

    def clear(self) -> None:
        for node in self.nodes.values():
            node.remove()
        self.nodes = {}

    def draw(self, groups: dict[str, np.ndarray], voxel_size: float) -> None:
        """groups: kind ("seen", "empty", "unseen", "occluders") → (K, 3) centres, world."""
        self.clear()
        for kind, centres in groups.items():
            if len(centres) == 0:
                continue
            self.nodes[kind] = self.scene.add_point_cloud(
                f"/voxels/{kind}",
                np.asarray(centres, dtype=np.float32),
                colors=VOXEL_COLOURS[kind],
                point_size=voxel_size * (1.3 if kind == "occluders" else 0.9),
                point_shape="square",
                point_shading="flat",
            )


# ---------------------------------------------------------------- the robot


class RobotLayer:
    """The UR10 URDF (example-robot-data, through yourdfpy and viser.extras.ViserUrdf), posed at
    joint configurations from planner.cell.robot, and an animator that plays the joint-space move
    from the current view's configuration to the planned one (linear in joint space, with the
    ±2π joints taking the short way, as planner.cell.robot.joint_distance measures the move)."""

    HOLD_START, MOVE, HOLD_END = 0.5, 1.4, 0.8  # s

    MESHES = ("light", "detailed")  # collision STLs (≈6k triangles) or visual DAEs (≈116k)

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, meshes: str = "light", animator: bool = True):
        from planner.cell.robot import WRAPPED_JOINTS

        self.target = target  # ViserUrdf draws on a server (every browser) or one client
        self.root = target.scene.add_frame("/robot", show_axes=False)
        self.wrapped = np.asarray(WRAPPED_JOINTS)
        self.q = None
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._move: tuple[np.ndarray, np.ndarray, float] | None = None  # (q_from, q_to, start time)
        self.loop = True
        self._stopped = False
        self.urdf: Any = None  # viser.extras.ViserUrdf once set_meshes ran
        self.meshes: str | None = None
        self.set_meshes(meshes)
        self._thread = None
        if animator:  # without one (exports), a move is shown as its start pose
            self._thread = threading.Thread(target=self._run, name="dnbv-robot-animator", daemon=True)
            self._thread.start()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.urdf.get_actuated_joint_names()

    def set_mount(self, transform_base_to_world: np.ndarray) -> None:
        self.root.wxyz = wxyz_of(transform_base_to_world[:3, :3])
        self.root.position = transform_base_to_world[:3, 3]

    def set_visible(self, visible: bool) -> None:
        if self.root.visible != visible:
            self.root.visible = visible

    def set_meshes(self, meshes: str) -> None:
        """Show the URDF's collision meshes ("light", ≈6k triangles: fast in a browser without a
        GPU, where the visual meshes render at a few frames per second) or its visual meshes
        ("detailed", ≈116k triangles). One set is loaded at a time (half the pose messages)."""
        from viser.extras import ViserUrdf

        from planner.cell.robot import ur10_urdf_path

        if meshes not in self.MESHES:
            raise ValueError(f"UR10 meshes {meshes!r}: expected one of {self.MESHES}")
        if meshes == self.meshes:
            return
        with self._lock:
            if self.urdf is not None:
                self.urdf.remove()
            light = meshes == "light"
            self.urdf = ViserUrdf(
                self.target,
                ur10_urdf_path(),
                root_node_name="/robot",
                load_meshes=not light,
                load_collision_meshes=light,
                collision_mesh_color_override=(190, 192, 200) if light else None,
            )
            self.meshes = meshes
            if self.q is not None:
                q, self.q = self.q, None
                self._apply(q)

    def pose(self, q: np.ndarray) -> None:
        """Pose the arm at q (6,) rad and stop any animation."""
        with self._lock:
            self._move = None
            self._apply(q)

    def show_move(self, q_from: np.ndarray, q_to: np.ndarray | None) -> None:
        """Pose at q_from now; then (in the animator thread) move to q_to, hold, and repeat while
        ``loop`` is set. q_to None or equal to q_from: just the pose."""
        with self._lock:
            self._apply(q_from)
            if q_to is None or np.allclose(q_from, q_to) or self._thread is None:
                self._move = None
            else:
                self._move = (np.array(q_from, float), np.array(q_to, float), time.perf_counter())
                self._wake.notify()

    def interpolate(self, q_from: np.ndarray, q_to: np.ndarray, t: float) -> np.ndarray:
        delta = np.asarray(q_to, float) - np.asarray(q_from, float)
        delta = np.where(self.wrapped, (delta + np.pi) % (2 * np.pi) - np.pi, delta)
        return np.asarray(q_from, float) + float(np.clip(t, 0.0, 1.0)) * delta

    def _apply(self, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=np.float64)
        if self.q is not None and np.array_equal(q, self.q):
            return  # unchanged: send nothing
        self.urdf.update_cfg(q)
        self.q = q

    def _run(self) -> None:
        period = 1.0 / 30.0
        while True:
            with self._lock:
                while self._move is None and not self._stopped:
                    self._wake.wait()
                if self._stopped:
                    return
                move = self._move
                if move is None:
                    continue
                q_from, q_to, started = move
                cycle = self.HOLD_START + self.MOVE + self.HOLD_END
                elapsed = time.perf_counter() - started
                if not self.loop and elapsed > cycle:
                    self._apply(q_to)
                    self._move = None
                    continue
                phase = elapsed % cycle
                t = (phase - self.HOLD_START) / self.MOVE
                t = 0.5 - 0.5 * math.cos(math.pi * float(np.clip(t, 0.0, 1.0)))  # ease in and out
                self._apply(self.interpolate(q_from, q_to, t))
            time.sleep(period)

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            self._wake.notify()
