"""The tessellated view dome (paper sec. 4.1, Fig. 3–4).

Candidate camera positions are the face centres of a geodesic sphere: an icosahedron in the
standard orientation (vertices: cyclic permutations of (0, ±1, ±φ)), each face split into four
``subdivisions`` times, every new vertex pushed onto the unit sphere. Only faces whose centre
direction makes an angle θ ≤ θ_lim with the table normal are kept (eq. 3–4). With the defaults
(2 subdivisions, θ_lim = 45°) that is exactly the paper's n₁ = 44 views (the next face is at 45.01°).

Method notes (choices where the paper is silent):

* **Dome frame.** Directions are built with +z as the table normal and then rotated into the
  world by the smallest rotation that takes +z to the scene's table normal. Azimuth 0 is the
  dome frame's +x (world +x when the normal is world +z).
* **Spiral index (1-based at every edge a person sees).** Rings are the breadth-first layers of
  the face-adjacency graph (faces sharing an edge) starting from the faces closest to the pole.
  View 1 is the pole-closest face with the smallest azimuth in [0, 2π). Inside each ring the
  faces go counter-clockwise (increasing azimuth, seen from above) starting at the face whose
  azimuth follows the last face labelled in the previous ring, so the index runs as one spiral
  from the pole to the θ_lim boundary.
* **Face of a direction.** Faces of the subdivision tile the sphere as spherical triangles (a
  midpoint pushed onto the sphere stays on its edge's great circle), so a direction is located
  by descending the subdivision tree: test the 20 icosahedron faces, then the centre child's three edges per level,
  with half-space tests against the edges' great-circle planes (`locate_faces`). That is
  60 + 3n plane tests per point instead of the paper's distances to all vertices (sec. 4.2,
  footnote 1). Points on a shared edge go to the face they are most inside of (ties: lowest id).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numba import njit

from planner.base import validate
from planner.base.errors import InputError

MAX_SUBDIVISIONS = 7

GOLDEN_RATIO = (1.0 + np.sqrt(5.0)) / 2.0
_ON_EDGE_TOLERANCE = 1e-12


@dataclass(frozen=True)
class GeodesicSphere:
    """A subdivided icosahedron on the unit sphere, with its subdivision tree.

    vertices: (V, 3) float64, unit vectors, dome frame (+z = table normal).
    faces_per_level: faces of level l as (20·4^l, 3) int64 vertex indices, counter-clockwise
        seen from outside; the children of face f of level l are faces 4f..4f+3 of level l+1.
    """

    vertices: np.ndarray
    faces_per_level: tuple[np.ndarray, ...]

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int64 faces of the finest level."""
        return self.faces_per_level[-1]

    @property
    def subdivisions(self) -> int:
        return len(self.faces_per_level) - 1


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """The regular icosahedron in the standard orientation.

    Returns vertices (12, 3) unit vectors and faces (20, 3) int64, counter-clockwise seen from
    outside (the face normal points away from the centre).
    """
    phi = GOLDEN_RATIO
    corners = []
    for a in (-1.0, 1.0):
        for b in (-phi, phi):
            corners += [(0.0, a, b), (a, b, 0.0), (b, 0.0, a)]  # cyclic permutations of (0, ±1, ±φ)
    vertices = np.array(corners, dtype=np.float64)
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    # Faces are the triples of mutually adjacent vertices (edge length 2 before normalising).
    edge_cos = float(vertices[0] @ vertices[np.argsort(-(vertices @ vertices[0]))[1]])
    adjacent = np.isclose(vertices @ vertices.T, edge_cos)
    faces = []
    for i in range(12):
        for j in range(i + 1, 12):
            for k in range(j + 1, 12):
                if adjacent[i, j] and adjacent[j, k] and adjacent[i, k]:
                    tri = [i, j, k]
                    a, b, c = vertices[tri]
                    if np.dot(np.cross(b - a, c - a), a + b + c) < 0.0:
                        tri = [i, k, j]
                    faces.append(tri)
    return vertices, np.array(faces, dtype=np.int64)


@lru_cache(maxsize=8)
def geodesic_sphere(subdivisions: int) -> GeodesicSphere:
    """Subdivide the icosahedron ``subdivisions`` times (each face into four), on the unit sphere."""
    validate.integer(subdivisions, "subdivisions", 0, MAX_SUBDIVISIONS)
    vertices, faces = icosahedron()
    vertex_list = [v for v in vertices]
    levels = [faces]
    midpoint_of: dict[tuple[int, int], int] = {}  # this level's edge midpoints, cleared per level

    def midpoint(i: int, j: int) -> int:
        key = (i, j) if i < j else (j, i)
        if key not in midpoint_of:
            m = vertex_list[i] + vertex_list[j]
            vertex_list.append(m / np.linalg.norm(m))
            midpoint_of[key] = len(vertex_list) - 1
        return midpoint_of[key]

    for _ in range(int(subdivisions)):
        midpoint_of.clear()
        children = np.empty((4 * len(faces), 3), dtype=np.int64)
        for f, (a, b, c) in enumerate(faces):
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            children[4 * f : 4 * f + 4] = [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        faces = children
        levels.append(faces)
    sphere = GeodesicSphere(np.array(vertex_list), tuple(levels))
    for array in (sphere.vertices, *sphere.faces_per_level):
        array.setflags(write=False)
    return sphere


def _edge_plane_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals of the three great-circle planes bounding each spherical triangle.

    Returns (F, 3, 3): row e of face f is the normal of the plane through edge e; a direction d
    is inside face f iff d · n ≥ 0 for its three rows, and d · n is the sine of the angle to that
    edge's great circle.
    """
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    normals = np.stack([np.cross(a, b), np.cross(b, c), np.cross(c, a)], axis=1)
    return normals / np.linalg.norm(normals, axis=2, keepdims=True)


@lru_cache(maxsize=8)
def _edge_planes_per_level(subdivisions: int) -> tuple[np.ndarray, ...]:
    sphere = geodesic_sphere(subdivisions)
    return tuple(_edge_plane_normals(sphere.vertices, f) for f in sphere.faces_per_level)


def _min_over_edges(values: np.ndarray) -> np.ndarray:
    """Minimum over a last axis of length 3 (elementwise: numpy's reduce is slow on tiny axes)."""
    return np.minimum(np.minimum(values[..., 0], values[..., 1]), values[..., 2])


# The centre child (ab, bc, ca) has edges ab-bc, bc-ca, ca-ab: the corner child beyond each.
_CORNER_CHILD_BEYOND_CENTRE_EDGE = np.array([1, 2, 0], dtype=np.int64)


def locate_faces(directions: np.ndarray, subdivisions: int) -> np.ndarray:
    """Finest-level face of the geodesic sphere each direction points into (sec. 4.2).

    directions: (M, 3) float64, dome frame, need not be unit length (must be non-zero).
    Returns (M,) int64 face ids into ``geodesic_sphere(subdivisions).faces``.

    Descends the subdivision tree. Level 0: the most-inside of the 20 faces (max over faces of
    the min over its three edge planes). Each finer level: the point is in the centre child
    unless it is beyond one of the centre child's three edges, and then it is in the corner
    child behind the edge it is most beyond. So 60 + 3·subdivisions plane tests per direction,
    in a numba loop (a numpy version spends its time on (M, 20, 3) temporaries).
    """
    directions = np.ascontiguousarray(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
    return _locate_faces_kernel(
        directions, *_descent_tables(subdivisions), _CORNER_CHILD_BEYOND_CENTRE_EDGE, _ON_EDGE_TOLERANCE
    )


@lru_cache(maxsize=8)
def _descent_tables(subdivisions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Level-0 edge planes (20, 3, 3), the centre children's edge planes of all finer levels
    stacked (Σ 3·F_l, 3), and each level's first row in the stack."""
    planes = _edge_planes_per_level(subdivisions)
    centre_planes = [p[3::4].reshape(-1, 3) for p in planes[1:]]
    stacked = np.ascontiguousarray(np.concatenate(centre_planes)) if centre_planes else np.zeros((0, 3))
    level_offsets = np.cumsum([0] + [len(c) for c in centre_planes]).astype(np.int64)
    return np.ascontiguousarray(planes[0]), stacked, level_offsets


@njit(cache=True, nogil=True)
def _locate_faces_kernel(directions, planes0, centre_planes, level_offsets, corner_child, tolerance):
    n = directions.shape[0]
    out = np.empty(n, dtype=np.int64)
    for m in range(n):
        x, y, z = directions[m, 0], directions[m, 1], directions[m, 2]
        best, face = -np.inf, 0
        for f in range(20):
            inside = np.inf
            for e in range(3):
                s = planes0[f, e, 0] * x + planes0[f, e, 1] * y + planes0[f, e, 2] * z
                inside = min(inside, s)
            if inside > best:
                best, face = inside, f
        for level in range(level_offsets.shape[0] - 1):
            base = level_offsets[level] + 3 * face  # rows of this parent's centre child
            lowest, edge = np.inf, 0
            for e in range(3):
                row = base + e
                s = centre_planes[row, 0] * x + centre_planes[row, 1] * y + centre_planes[row, 2] * z
                if s < lowest:
                    lowest, edge = s, e
            face = 4 * face + (3 if lowest >= -tolerance else corner_child[edge])
        out[m] = face
    return out


def locate_faces_brute_force(directions: np.ndarray, subdivisions: int) -> np.ndarray:
    """Reference for `locate_faces`: test every finest face (O(F) per direction)."""
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    planes = _edge_planes_per_level(subdivisions)[-1]
    return np.argmax(_min_over_edges((directions @ planes.reshape(-1, 3).T).reshape(len(directions), -1, 3)), axis=1)


def rotation_z_to(normal: np.ndarray) -> np.ndarray:
    """(3, 3) smallest rotation taking +z onto the unit vector ``normal`` (Rodrigues)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s, c = np.linalg.norm(axis), float(z @ n)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * skew + (1 - c) * skew @ skew


def _face_adjacency(faces: np.ndarray) -> list[list[int]]:
    """For each face, the faces that share an edge with it."""
    by_edge: dict[tuple[int, int], list[int]] = {}
    for f, tri in enumerate(faces):
        for e in range(3):
            i, j = int(tri[e]), int(tri[(e + 1) % 3])
            by_edge.setdefault((min(i, j), max(i, j)), []).append(f)
    neighbours: list[list[int]] = [[] for _ in range(len(faces))]
    for pair in by_edge.values():
        if len(pair) == 2:
            neighbours[pair[0]].append(pair[1])
            neighbours[pair[1]].append(pair[0])
    return neighbours


def spiral_order(directions: np.ndarray, theta: np.ndarray, neighbours: list[list[int]]) -> np.ndarray:
    """Order views in a spiral from the pole (sec. 4.1; rule in the module docstring).

    directions: (N, 3) unit, dome frame; theta: (N,) rad; neighbours: per view, adjacent views.
    Returns (N,) int64: the input positions in spiral order (element 0 becomes view 1).
    """
    n = len(theta)
    azimuth = np.mod(np.arctan2(directions[:, 1], directions[:, 0]), 2.0 * np.pi)
    closest = np.flatnonzero(theta <= theta.min() + 1e-9)
    ring = np.full(n, -1)
    ring[closest] = 0
    frontier = list(closest)
    while frontier:  # breadth-first layers of the face graph
        nxt = []
        for f in frontier:
            for g in neighbours[f]:
                if ring[g] < 0:
                    ring[g] = ring[f] + 1
                    nxt.append(g)
        frontier = nxt
    ring[ring < 0] = ring.max() + 1  # disconnected leftovers (cannot happen on a dome) go last
    order: list[int] = []
    last_azimuth = -1e-9  # so view 1 is the smallest azimuth in [0, 2π)
    for k in range(ring.max() + 1):
        members = np.flatnonzero(ring == k)
        ccw = np.mod(azimuth[members] - last_azimuth - 1e-9, 2.0 * np.pi)
        members = members[np.lexsort((members, ccw))]
        order.extend(int(m) for m in members)
        last_azimuth = azimuth[members[-1]]
    return np.array(order, dtype=np.int64)


@dataclass(frozen=True)
class Dome:
    """The views of one scene: positions on the sphere of ``radius`` around ``target_in_world``.

    All arrays are 0-based in spiral order (row i is view i + 1).
      directions: (N, 3) unit vectors from the target to each camera position, world frame.
      positions_in_world: (N, 3) metres, world frame = target + radius · direction.
      theta: (N,) rad, view angle to the table normal (eq. 3).
      triangles_in_world: (N, 3, 3) metres, the facet's corners on the sphere (for drawing).
      neighbours: per view, the 0-based indices of views sharing an edge with it.
      face_ids: (N,) finest-level face id in ``geodesic_sphere(subdivisions)`` of each view.
    """

    radius: float
    theta_lim: float
    subdivisions: int
    target_in_world: np.ndarray
    normal_in_world: np.ndarray
    rotation_dome_to_world: np.ndarray
    directions: np.ndarray
    positions_in_world: np.ndarray
    theta: np.ndarray
    triangles_in_world: np.ndarray
    neighbours: tuple[tuple[int, ...], ...]
    face_ids: np.ndarray
    view_of_face: np.ndarray = field(repr=False)  # (F,) int64: 0-based view of each face, or -1

    @property
    def n_views(self) -> int:
        return len(self.theta)

    @property
    def indices(self) -> np.ndarray:
        """(N,) int64 view indices as people see them: 1..N."""
        return np.arange(1, self.n_views + 1)

    def geodesic_angles(self) -> np.ndarray:
        """(N, N) rad, angle between view directions θ_{t+1,t} (eq. 8)."""
        return geodesic_angles(self.directions)

    def views_of_directions(self, directions_in_world: np.ndarray) -> np.ndarray:
        """(M,) int64 0-based view each world-frame direction projects to, or -1 (outside the dome)."""
        directions_in_dome = np.asarray(directions_in_world, dtype=np.float64) @ self.rotation_dome_to_world
        return self.view_of_face[locate_faces(directions_in_dome, self.subdivisions)]


def geodesic_angles(directions: np.ndarray) -> np.ndarray:
    """(N, N) rad: arccos(v_i · v_j) for unit directions (N, 3) (eqs. 2 and 8)."""
    return np.arccos(np.clip(directions @ directions.T, -1.0, 1.0))


@lru_cache(maxsize=8)
def _nearest_facet_angle(subdivisions: int) -> float:
    sphere = geodesic_sphere(subdivisions)
    centres = sphere.vertices[sphere.faces].sum(axis=1)
    return float(np.arccos(np.clip((centres[:, 2] / np.linalg.norm(centres, axis=1)).max(), -1.0, 1.0)))


def check_theta_lim(theta_lim: float, subdivisions: int) -> None:
    """InputError unless θ_lim (rad) keeps at least one facet of the dome at ``subdivisions``."""
    nearest = _nearest_facet_angle(int(subdivisions))
    if theta_lim + 1e-9 < nearest:
        raise InputError(
            f"theta_lim {np.rad2deg(theta_lim):.2f}° keeps no facet of the dome at {subdivisions} subdivisions "
            f"(the facet nearest the normal is at {np.rad2deg(nearest):.2f}°)"
        )


def build_dome(
    target_in_world=(0.0, 0.0, 0.0),
    normal_in_world=(0.0, 0.0, 1.0),
    radius: float = 0.7,
    theta_lim: float = np.deg2rad(45.0),
    subdivisions: int = 2,
) -> Dome:
    """Build the dome of views (sec. 4.1). ``theta_lim`` in rad, ``radius`` in metres."""
    target = validate.array(target_in_world, "dome: target", (3,))
    normal = validate.array(normal_in_world, "dome: normal", (3,))
    if not (np.all(np.isfinite(target)) and np.all(np.isfinite(normal))):
        raise InputError("dome: target and normal must be finite")
    if np.linalg.norm(normal) < 1e-9:
        raise InputError("dome: the table normal must be non-zero")
    radius = validate.number(radius, "dome radius", 0.0, low_open=True)
    theta_lim = validate.number(theta_lim, "theta_lim (rad)", 0.0, np.pi / 2, low_open=True)
    subdivisions = validate.integer(subdivisions, "dome subdivisions", 0, MAX_SUBDIVISIONS)
    normal = normal / np.linalg.norm(normal)
    sphere = geodesic_sphere(subdivisions)
    corners = sphere.vertices[sphere.faces]  # (F, 3, 3)
    centres = corners.sum(axis=1)
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    theta_all = np.arccos(np.clip(centres[:, 2], -1.0, 1.0))
    check_theta_lim(theta_lim, subdivisions)
    kept = np.flatnonzero(theta_all <= theta_lim + 1e-9)
    adjacency = _face_adjacency(sphere.faces)
    position_in_kept = {int(f): i for i, f in enumerate(kept)}
    kept_neighbours = [[position_in_kept[g] for g in adjacency[f] if g in position_in_kept] for f in kept]
    order = spiral_order(centres[kept], theta_all[kept], kept_neighbours)
    face_ids = kept[order]
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    neighbours = tuple(tuple(sorted(int(rank[g]) for g in kept_neighbours[i])) for i in order)
    rotation = rotation_z_to(normal)
    directions = centres[face_ids] @ rotation.T
    view_of_face = np.full(len(sphere.faces), -1, dtype=np.int64)
    view_of_face[face_ids] = np.arange(len(face_ids))
    dome = Dome(
        radius=float(radius),
        theta_lim=float(theta_lim),
        subdivisions=int(subdivisions),
        target_in_world=target,
        normal_in_world=normal,
        rotation_dome_to_world=rotation,
        directions=directions,
        positions_in_world=target + radius * directions,
        theta=theta_all[face_ids],
        triangles_in_world=target + radius * (corners[face_ids] @ rotation.T),
        neighbours=neighbours,
        face_ids=face_ids,
        view_of_face=view_of_face,
    )
    for array in (
        dome.target_in_world,
        dome.normal_in_world,
        dome.rotation_dome_to_world,
        dome.directions,
        dome.positions_in_world,
        dome.theta,
        dome.triangles_in_world,
        dome.face_ids,
        dome.view_of_face,
    ):
        array.setflags(write=False)
    return dome
