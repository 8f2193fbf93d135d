"""Pictures from planner data, in numpy only (no viser): colour maps, cloud thinning, the camera
preview. `dnbv_viz.layers` sends what these make; controllers use them in workers."""

from __future__ import annotations

import numpy as np

from planner.cell.pinhole_camera import project_to_pixels
from planner.cell.scene_spec import Sensor

# The cloud by height: dark umber (the table) → sienna → tan, a low-chroma brown ramp of rising
# lightness. The dome's colours (dnbv_viz.layers: free yellow, occluded purple, unreachable grey,
# current blue, planned red, label green, own label cyan, the paths' orange, cyan, magenta,
# blue and lime, the white target) are all saturated hues or neutrals, so none of them appears
# in the cloud: every height colour is ≥ 25 CIELAB ΔE from each of them (tests/app/test_app.py).
HEIGHT_STOPS = np.array(
    [[75, 50, 40], [115, 75, 50], [155, 105, 70], [195, 140, 95], [225, 185, 140]], dtype=np.float64
)
# The dome's value modes (P_total, m_i): slate → blue → teal → green → olive → brown.
VALUE_STOPS = np.array(
    [[95, 105, 120], [40, 110, 200], [20, 170, 170], [90, 190, 70], [150, 150, 40], [130, 80, 40]], dtype=np.float64
)

Clouds = dict[str, tuple[np.ndarray, np.ndarray]]  # key → (points (K, 3) float32, colours (K, 3) uint8)


def ramp(values: np.ndarray, lo: float, hi: float, stops: np.ndarray = VALUE_STOPS) -> np.ndarray:
    """(N,) values → (N, 3) uint8 colours on a piecewise-linear ramp over [lo, hi]."""
    values = np.asarray(values, dtype=np.float64)
    t = np.clip((values - lo) / max(hi - lo, 1e-12), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(t.astype(np.int64), len(stops) - 2)
    f = (t - i)[:, None]
    return (stops[i] * (1.0 - f) + stops[i + 1] * f).astype(np.uint8)


def height_colours(points_in_world: np.ndarray, mount=None, top: float = 0.6) -> np.ndarray:
    """(N, 3) uint8 cloud colours by height (m) above the table plane of ``mount`` (a
    `planner.cell.robot_mount.RobotMount`; default: the default mount's, z = 0): `HEIGHT_STOPS` over [0, top]."""
    from planner.cell.robot_mount import default_mount

    heights = (default_mount() if mount is None else mount).height_above_table(points_in_world)
    return ramp(heights, 0.0, top, HEIGHT_STOPS)


def subsample(n: int, limit: int, seed: int = 0) -> np.ndarray:
    """Sorted indices of at most ``limit`` of ``n`` items (all of them if n ≤ limit); the same
    indices for the same (n, limit), so a redraw does not flicker."""
    if limit <= 0 or n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=limit, replace=False))


def thin_clouds(scene, max_points: int) -> Clouds:
    """The scene's clouds for drawing: key (the sensor's name) → (points, colours by height), at
    most ``max_points`` in all, each cloud thinned in proportion."""
    clouds = [c for c in scene.clouds if len(c.points_in_world)]
    total = sum(len(c.points_in_world) for c in clouds)
    share = max_points / total if total > max_points else 1.0
    out: Clouds = {}
    for k, cloud in enumerate(clouds):
        points = cloud.points_in_world
        points = points[subsample(len(points), int(len(points) * share), seed=k)]
        out[cloud.sensor or f"cloud{k + 1}"] = (
            points.astype(np.float32),
            height_colours(points, scene.mount),
        )
    return out


def render_points(
    points_in_world: np.ndarray,
    colours: np.ndarray,
    transform_camera_to_world: np.ndarray,
    width: int,
    height: int,
    fx: float,
    fy: float,
    cx: float | None = None,
    cy: float | None = None,
    background=(255, 255, 255),
    splat: int = 2,
) -> np.ndarray:
    """What a pinhole camera sees of a coloured cloud: (height, width, 3) uint8.

    The camera is the planner's one pinhole model (`planner.cell.pinhole_camera`: OpenCV axes,
    +z optical axis, +x right, +y down, as `planner.cell.scene_spec.Sensor` and the UR10's camera
    frame; a point falls in the pixel whose centre is nearest). Each point covers a ``splat`` ×
    ``splat`` pixel block from that pixel right and down; the nearest point wins per pixel (a
    z-buffer: np.minimum.at of the depths per pixel). Points nearer than 1 mm are not drawn.
    """
    camera = Sensor(
        "preview",
        np.asarray(transform_camera_to_world, dtype=np.float64),
        width,
        height,
        fx,
        fy,
        (width - 1) / 2 if cx is None else cx,
        (height - 1) / 2 if cy is None else cy,
    )
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = background
    if len(points_in_world) == 0:
        return image
    u0, v0, z = project_to_pixels(camera, points_in_world)
    front = z > 1e-3
    u0, v0, z, c = u0[front], v0[front], z[front], colours[front]
    offsets = [(du, dv) for du in range(splat) for dv in range(splat)]
    u = np.concatenate([u0 + du for du, _ in offsets])
    v = np.concatenate([v0 + dv for _, dv in offsets])
    d = np.tile(z, len(offsets))
    c = np.tile(c, (len(offsets), 1))
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, d, c = u[inside], v[inside], d[inside], c[inside]
    if len(u) == 0:
        return image
    pixel = v * width + u
    depth = np.full(width * height, np.inf)
    np.minimum.at(depth, pixel, d)
    nearest = d == depth[pixel]
    image.reshape(-1, 3)[pixel[nearest]] = c[nearest]
    return image


# ---------------------------------------------------------------- people as capsules

CAPSULE_AROUND = 12  # vertices around a capsule's axis
CAPSULE_RINGS = 4  # rings per end cap, from its pole to its equator


def _capsule_template() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A capsule's vertices as directions in its own frame (z along the axis): (R, A, 3), which
    end each ring sits on ((R,) bool: the end), and its faces (F, 3) over the R × A grid."""
    top = np.linspace(0.0, np.pi / 2, CAPSULE_RINGS + 1)
    theta = np.concatenate([top, top + np.pi / 2])  # the end's cap, then the start's: the equator twice
    phi = np.linspace(0.0, 2 * np.pi, CAPSULE_AROUND, endpoint=False)
    directions = np.stack(
        [np.sin(theta)[:, None] * np.cos(phi), np.sin(theta)[:, None] * np.sin(phi), np.cos(theta)[:, None] + 0 * phi],
        axis=-1,
    )
    at_end = theta <= np.pi / 2
    rings, around = len(theta), CAPSULE_AROUND
    i, j = np.meshgrid(np.arange(rings - 1), np.arange(around), indexing="ij")
    a, b = i * around + j, i * around + (j + 1) % around
    c, d = a + around, b + around
    faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    return directions, at_end, faces


_TEMPLATE = _capsule_template()


def capsule_mesh(starts: np.ndarray, ends: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One triangle mesh of capsules (a cylinder between two half spheres; a sphere where start
    = end) for drawing: starts, ends (C, 3) m, radii (C,) m → (vertices (V, 3) float32, faces
    (F, 3) uint32)."""
    starts, ends = np.asarray(starts, np.float64).reshape(-1, 3), np.asarray(ends, np.float64).reshape(-1, 3)
    radii = np.asarray(radii, np.float64).reshape(-1)
    directions, at_end, faces = _TEMPLATE
    axis = ends - starts
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    z = np.where(length > 1e-9, axis / np.maximum(length, 1e-12), [[0.0, 0.0, 1.0]])
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    frames = np.stack([x, y, z], axis=1)  # (C, 3 local axes, 3 world)
    offsets = np.einsum("raj,cjk->crak", directions, frames) * radii[:, None, None, None]
    centres = np.where(at_end[None, :, None, None], ends[:, None, None, :], starts[:, None, None, :])
    vertices = (centres + offsets).reshape(-1, 3).astype(np.float32)
    per = directions.shape[0] * directions.shape[1]
    all_faces = (faces[None] + per * np.arange(len(starts))[:, None, None]).reshape(-1, 3).astype(np.uint32)
    return vertices, all_faces
