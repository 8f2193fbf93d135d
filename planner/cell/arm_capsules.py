"""The UR10 as capsules for the swept-volume checks: fitted to the URDF's link meshes (the long links
in pieces) and the camera body, posed by forward kinematics."""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from planner.cell.joint_chain import JointChain, joint_chain, joint_frames
from planner.cell.robot import CAMERA_BODY_MAX_IN_CAMERA, CAMERA_BODY_MIN_IN_CAMERA, UR10, ur10_urdf_path
from planner.cell.robot_mount import default_mount
from planner.cell.view_kinematics import robot_for

#: Capsules per link for the long links (others: one). Upper arm and forearm: joint housing, tube, housing.
DEFAULT_PIECES: tuple[tuple[str, int], ...] = (("upper_arm_link", 3), ("forearm_link", 3))


CAMERA_BODY_LINK = "camera_body"  # the name of the camera body's capsule (no URDF link: the mount's)


CUT_GRID = 12  # steps of the grid the cut positions of a multi-piece link are chosen on


_ROUNDING = 1e-6  # m, added to fitted radii


ARMS: dict[bytes, SweptArm] = {}


@dataclass(frozen=True, eq=False)
class LinkMesh:
    """One collision mesh of the UR10 in its joint's frame.

    link: URDF link name; joint: pinocchio joint index carrying it (0 = base_link, fixed);
    vertices_in_joint: (V, 3) m; triangles: (T, 3) int64 vertex indices.
    """

    link: str
    joint: int
    vertices_in_joint: np.ndarray
    triangles: np.ndarray


@dataclass(frozen=True, eq=False)
class LinkCapsules:
    """C capsules fixed on the UR10's joints, in the joints' frames.

    links: (C,) URDF link of each capsule (a link may have several); joints: (C,) int64 pinocchio
    joint index carrying it (0 = base_link, fixed); start_in_joint, end_in_joint: (C, 3) m, the
    segment; radius: (C,) m. Arrays are read-only.
    """

    links: tuple[str, ...]
    joints: np.ndarray
    start_in_joint: np.ndarray
    end_in_joint: np.ndarray
    radius: np.ndarray

    def __post_init__(self) -> None:
        for name in ("joints", "start_in_joint", "end_in_joint", "radius"):
            array = np.array(getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_capsules(self) -> int:
        return len(self.links)


_BOX_TRIANGLES = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4]]
    + [[1, 5, 7], [1, 7, 3]]
)


def _corners(triangle) -> tuple[int, int, int]:
    return triangle[0], triangle[1], triangle[2]  # a coal.Triangle: indexable, not iterable


def link_meshes(robot: UR10) -> tuple[LinkMesh, ...]:
    """The arm's collision meshes (the table excluded), vertices in their joint's frame (m)."""
    meshes = []
    for obj in robot.collision_model.geometryObjects:
        if obj.parentJoint == 0 and not obj.name.startswith("base_link"):
            continue  # the table (and anything else fixed in the world that is not the arm)
        geometry = obj.geometry
        if hasattr(geometry, "vertices"):
            vertices = np.array(geometry.vertices(), dtype=np.float64)
            triangles = np.array([_corners(geometry.tri_indices(i)) for i in range(geometry.num_tris)], dtype=np.int64)
        else:  # coal.Box: its corners, sign pattern (±x, ±y, ±z) with z fastest
            half = np.asarray(geometry.halfSide, dtype=np.float64)
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
            vertices, triangles = signs * half, _BOX_TRIANGLES
        placement = obj.placement.homogeneous  # joint ← geometry
        vertices_in_joint = vertices @ placement[:3, :3].T + placement[:3, 3]
        meshes.append(LinkMesh(obj.name.removesuffix("_0"), int(obj.parentJoint), vertices_in_joint, triangles))
    return tuple(meshes)


def perpendicular_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) completing the unit ``direction`` (3,) to a right-handed basis."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(direction, u)


def _direction(theta: float, phi: float) -> np.ndarray:
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def _capsule_around(points: np.ndarray, direction: np.ndarray, u: np.ndarray, v: np.ndarray, cu: float, cv: float):
    """The tightest capsule (start (3,), end (3,), radius) with axis ``direction`` through cu·u + cv·v
    holding all ``points`` (P, 3) (module notes: r = largest distance from the axis, ends pulled in)."""
    t = points @ direction
    du = points @ u - cu
    dv = points @ v - cv
    distance_sq = du * du + dv * dv
    radius = math.sqrt(float(distance_sq.max()))
    reach = np.sqrt(np.maximum(radius * radius - distance_sq, 0.0))
    t_start, t_end = float(np.min(t + reach)), float(np.max(t - reach))
    if t_start > t_end:  # a sphere holds them: |t_i − m| ≤ reach_i for the midpoint m
        t_start = t_end = 0.5 * (t_start + t_end)
    centre = cu * u + cv * v
    return centre + t_start * direction, centre + t_end * direction, radius


def _capsule_volume(start: np.ndarray, end: np.ndarray, radius: float) -> float:
    return math.pi * radius * radius * float(np.linalg.norm(end - start)) + 4.0 / 3.0 * math.pi * radius**3


def _principal_axis(points: np.ndarray) -> np.ndarray:
    centred = points - points.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)
    return vectors[:, -1]


def _axis_capsule(points: np.ndarray, direction: np.ndarray):
    """The capsule of axis ``direction`` through the middle of the points' extent across it."""
    u, v = perpendicular_basis(direction)
    pu, pv = points @ u, points @ v
    return _capsule_around(points, direction, u, v, 0.5 * float(pu.min() + pu.max()), 0.5 * float(pv.min() + pv.max()))


def fit_capsule(points, refine: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """A small capsule holding all ``points`` (P, 3) m: (start (3,), end (3,), radius m).

    Axis from the principal axis through the middle of the points' extent, then (``refine``)
    Nelder-Mead on (axis angles, axis offset) minimising the volume. Any axis gives a capsule that
    holds every point (module notes), so the result is conservative whatever the optimiser does;
    the radius carries 1e-6 m for rounding.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0 or not np.all(np.isfinite(points)):
        raise ValueError("fit_capsule: expected a non-empty finite (P, 3) array of points (m)")
    direction = _principal_axis(points)
    start, end, radius = _axis_capsule(points, direction)
    if refine and len(points) > 2:
        u, v = perpendicular_basis(direction)
        middle = 0.5 * (start + end)
        theta, phi = math.acos(max(-1.0, min(1.0, float(direction[2])))), math.atan2(direction[1], direction[0])

        def volume(x: np.ndarray) -> float:
            d = _direction(float(x[0]), float(x[1]))
            du, dv = perpendicular_basis(d)
            offset = middle + x[2] * u + x[3] * v
            return _capsule_volume(*_capsule_around(points, d, du, dv, float(offset @ du), float(offset @ dv)))

        best = minimize(
            volume, np.array([theta, phi, 0.0, 0.0]), method="Nelder-Mead", options={"maxiter": 400, "xatol": 1e-5}
        )
        if best.fun < _capsule_volume(start, end, radius):
            x = best.x
            d = _direction(float(x[0]), float(x[1]))
            du, dv = perpendicular_basis(d)
            offset = middle + x[2] * u + x[3] * v
            start, end, radius = _capsule_around(points, d, du, dv, float(offset @ du), float(offset @ dv))
    return np.asarray(start), np.asarray(end), radius + _ROUNDING


def _slab_points(mesh: LinkMesh, axis: np.ndarray, lower: float, upper: float) -> np.ndarray:
    """(P, 3) the mesh vertices with lower ≤ t ≤ upper along ``axis`` and the points where mesh
    edges cross the planes t = lower and t = upper (module notes: they hold the slab's surface)."""
    vertices = mesh.vertices_in_joint
    t = vertices @ axis
    parts = [vertices[(t >= lower) & (t <= upper)]]
    edges = np.concatenate([mesh.triangles[:, [0, 1]], mesh.triangles[:, [1, 2]], mesh.triangles[:, [2, 0]]])
    t_a, t_b = t[edges[:, 0]], t[edges[:, 1]]
    for plane in (lower, upper):
        if not math.isfinite(plane):
            continue
        crossing = (t_a - plane) * (t_b - plane) < 0.0
        a, b = edges[crossing, 0], edges[crossing, 1]
        fraction = (plane - t[a]) / (t[b] - t[a])
        parts.append(vertices[a] + fraction[:, None] * (vertices[b] - vertices[a]))
    return np.concatenate(parts)


def _pieces_of(mesh: LinkMesh, pieces: int) -> list[np.ndarray]:
    """The point sets of ``pieces`` slabs along the mesh's principal axis, cuts chosen on a grid
    (the split with the smallest total volume of the slabs' unrefined capsules)."""
    if pieces <= 1:
        return [mesh.vertices_in_joint]
    axis = _principal_axis(mesh.vertices_in_joint)
    t = mesh.vertices_in_joint @ axis
    grid = np.linspace(float(t.min()), float(t.max()), CUT_GRID + 1)[1:-1]
    best, best_volume = None, math.inf
    cache: dict[tuple[float, float], tuple[np.ndarray, float]] = {}

    def slab(lower: float, upper: float) -> tuple[np.ndarray, float]:
        if (lower, upper) not in cache:
            points = _slab_points(mesh, axis, lower, upper)
            capsule = _axis_capsule(points, _principal_axis(points)) if len(points) > 2 else None
            cache[lower, upper] = points, (math.inf if capsule is None else _capsule_volume(*capsule))
        return cache[lower, upper]

    for cuts in itertools.combinations(range(len(grid)), pieces - 1):
        bounds = [-math.inf, *(float(grid[i]) for i in cuts), math.inf]
        slabs = [slab(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
        volume = sum(v for _, v in slabs)
        if volume < best_volume:
            best, best_volume = [p for p, _ in slabs], volume
    assert best is not None
    return best


@functools.lru_cache(maxsize=4)
def _fitted_capsules(urdf: str, pieces: tuple[tuple[str, int], ...]) -> LinkCapsules:
    del urdf  # the cache key: the meshes are the URDF's, whatever the mount

    counts = dict(pieces)
    links, joints, starts, ends, radii = [], [], [], [], []
    for mesh in link_meshes(robot_for(default_mount())):
        for points in _pieces_of(mesh, counts.get(mesh.link, 1)):
            start, end, radius = fit_capsule(points)
            links.append(mesh.link)
            joints.append(mesh.joint)
            starts.append(start)
            ends.append(end)
            radii.append(radius)
    return LinkCapsules(
        tuple(links), np.array(joints, dtype=np.int64), np.array(starts), np.array(ends), np.array(radii)
    )


def link_capsules(pieces: tuple[tuple[str, int], ...] = DEFAULT_PIECES) -> LinkCapsules:
    """The UR10's capsules (module notes), fitted once per process from the URDF's collision meshes.

    pieces: (link, count) for links covered by more than one capsule.
    """
    return _fitted_capsules(str(ur10_urdf_path()), tuple(pieces))


@dataclass(frozen=True, eq=False)
class SweptArm:
    """What sweeping needs of one mounted UR10: its kinematic chain as arrays, and its capsules.

    chain: `planner.cell.joint_chain.JointChain` (the mount's kinematics as arrays). capsules:
    `LinkCapsules`. reach: (6, C) m, R_jc
    of the sampling bound: the furthest any point of capsule c can be from joint q_j's origin (0 if
    q_j does not move it).
    """

    chain: JointChain
    capsules: LinkCapsules
    reach: np.ndarray

    @property
    def transform_base_to_world(self) -> np.ndarray:
        return self.chain.transform_base_to_world


def camera_body_corners_in_joint(robot: UR10) -> tuple[int, np.ndarray]:
    """(the pinocchio joint carrying the camera, (8, 3) m the corners of its body box in that
    joint's frame: ``planner.cell.robot.CAMERA_BODY_*_IN_CAMERA`` through the mount's camera placement)."""
    frame = robot.model.frames[robot.camera_frame_id]
    low, high = np.array(CAMERA_BODY_MIN_IN_CAMERA), np.array(CAMERA_BODY_MAX_IN_CAMERA)
    corners_in_camera = np.array(
        [[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])]
    )
    placement = frame.placement.homogeneous  # joint ← camera
    return int(frame.parentJoint), corners_in_camera @ placement[:3, :3].T + placement[:3, 3]


def _with_camera_body(capsules: LinkCapsules, robot: UR10) -> LinkCapsules:
    """The link capsules and one more around the camera body (its box's corners: a capsule is
    convex, so it holds the box), on the joint that carries the camera."""
    joint, corners = camera_body_corners_in_joint(robot)
    start, end, radius = fit_capsule(corners)
    return LinkCapsules(
        (*capsules.links, CAMERA_BODY_LINK),
        np.r_[capsules.joints, joint],
        np.vstack([capsules.start_in_joint, start]),
        np.vstack([capsules.end_in_joint, end]),
        np.r_[capsules.radius, radius],
    )


def swept_arm(robot: UR10, pieces: tuple[tuple[str, int], ...] = DEFAULT_PIECES) -> SweptArm:
    """The `SweptArm` of ``robot`` (cached per mount and pieces)."""
    key = robot.mount.key() + repr(tuple(pieces)).encode()
    arm = ARMS.get(key)
    if arm is not None:
        return arm
    chain = joint_chain(robot)
    parents, translations, q_index = chain.parents, chain.translation_joint_in_parent, chain.q_index
    capsules = _with_camera_body(link_capsules(pieces), robot)
    extent = np.maximum(
        np.linalg.norm(capsules.start_in_joint, axis=1), np.linalg.norm(capsules.end_in_joint, axis=1)
    ) + np.asarray(capsules.radius)
    reach = np.zeros((robot.model.nq, capsules.n_capsules))
    for c, joint in enumerate(capsules.joints):
        distance, j = float(extent[c]), int(joint)
        while j > 0:  # walk to the base: joint j's origin is within `distance` of every capsule point
            reach[q_index[j], c] = distance
            distance += float(np.linalg.norm(translations[j]))  # |o_j − o_parent|
            j = int(parents[j])
    arm = SweptArm(chain, capsules, reach)
    ARMS[key] = arm
    return arm


def joint_transforms(arm: SweptArm, q) -> tuple[np.ndarray, np.ndarray]:
    """World ← joint j at each configuration: rotations (S, J, 3, 3) and translations (S, J, 3) m.

    q: (S, 6) rad (or (6,)). Joint 0 is base_link (the mount). Equals pinocchio's oMi, mapped to world.
    """
    rotations, translations = joint_frames(arm.chain, np.atleast_2d(np.asarray(q, dtype=np.float64)))
    return np.stack(rotations, axis=1), np.stack(translations, axis=1)


def capsule_segments(arm: SweptArm, q) -> tuple[np.ndarray, np.ndarray]:
    """The capsules' segments in world at each configuration q (S, 6) rad: starts, ends (S, C, 3) m."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    rotations, translations = joint_frames(arm.chain, q)
    capsules = arm.capsules
    n, count = len(q), capsules.n_capsules
    ends_in_world = np.empty((n, 2 * count, 3))  # starts then ends
    for joint in np.unique(capsules.joints):
        members = np.flatnonzero(capsules.joints == joint)
        points = np.concatenate([capsules.start_in_joint[members], capsules.end_in_joint[members]])  # (2m, 3)
        mapped = (rotations[joint].reshape(-1, 3) @ points.T).reshape(n, 3, -1).transpose(0, 2, 1)
        ends_in_world[:, np.r_[members, members + count]] = mapped + translations[joint][:, None, :]
    return ends_in_world[:, :count], ends_in_world[:, count:]
