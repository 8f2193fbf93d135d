"""Exact ray casting of capsules and spheres (the recorded people's bodies), a scene
`planner.io.synth.kinect_model.ray_cast_depth` takes beside Open3D's.

A capsule is the set of points within ``radius`` of its segment; a sphere is a capsule whose
segment is a point. A ray o + t·d (d as `ray_cast_depth` makes it: camera-frame z = 1, so t is the
depth along the ray's optical axis) meets it where it first comes within the radius of the
segment: the cylinder's quadratic, else the nearer end sphere's (Quílez's capsule intersection,
for a non-unit d). The surface is the primitive itself with its true normal, not the 24-facet
tessellation the datasets mesh it with (`planner.io.synth.primitives.capsule_mesh`: up to 0.9 %
of the radius inside a capsule's side, 3.4 % at its 12-step ends, flat normals). Only the pixels
whose jittered ray lies within a capsule's image-plane bounds (its bounding box's corners
projected, the pixel window widened by the frame's largest jitter) are tested.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.cell.scene_spec import Sensor


@njit(cache=True, nogil=True)
def _sphere_hit(ox, oy, oz, dx, dy, dz, cx, cy, cz, r):  # pragma: no cover - jitted
    """(t, nx, ny, nz) of the ray o + t·d's first hit (t > 0) of the sphere (c, r); t = inf: none."""
    ocx, ocy, ocz = ox - cx, oy - cy, oz - cz
    dd = dx * dx + dy * dy + dz * dz
    half_b = dx * ocx + dy * ocy + dz * ocz
    h = half_b * half_b - dd * (ocx * ocx + ocy * ocy + ocz * ocz - r * r)
    if h < 0.0:
        return np.inf, 0.0, 0.0, 0.0
    t = (-half_b - math.sqrt(h)) / dd
    if t <= 0.0:
        return np.inf, 0.0, 0.0, 0.0
    return t, (ox + t * dx - cx) / r, (oy + t * dy - cy) / r, (oz + t * dz - cz) / r


@njit(cache=True, nogil=True)
def _capsule_hit(ox, oy, oz, dx, dy, dz, ax, ay, az, bx, by, bz, r):  # pragma: no cover - jitted
    """(t, nx, ny, nz) of the ray o + t·d's first hit of the capsule a–b of radius r (t = inf:
    none). Scalars in, scalars out: array slices per ray (reference-counted views) made the cast
    several times slower."""
    bax, bay, baz = bx - ax, by - ay, bz - az
    oax, oay, oaz = ox - ax, oy - ay, oz - az
    baba = bax * bax + bay * bay + baz * baz
    if baba <= 1e-18:
        return _sphere_hit(ox, oy, oz, dx, dy, dz, ax, ay, az, r)
    bard = bax * dx + bay * dy + baz * dz
    baoa = bax * oax + bay * oay + baz * oaz
    rdoa = dx * oax + dy * oay + dz * oaz
    oaoa = oax * oax + oay * oay + oaz * oaz
    dd = dx * dx + dy * dy + dz * dz
    qa = baba * dd - bard * bard
    if qa <= 1e-12 * baba * dd:  # along the axis: an end sphere first
        first = _sphere_hit(ox, oy, oz, dx, dy, dz, ax, ay, az, r)
        second = _sphere_hit(ox, oy, oz, dx, dy, dz, bx, by, bz, r)
        return first if first[0] <= second[0] else second
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    if h < 0.0:  # further than r from the axis' line everywhere: from the segment too
        return np.inf, 0.0, 0.0, 0.0
    t = (-qb - math.sqrt(h)) / qa
    y = baoa + t * bard
    if 0.0 < y < baba and t > 0.0:
        s = y / baba
        nx = ox + t * dx - ax - s * bax
        ny = oy + t * dy - ay - s * bay
        nz = oz + t * dz - az - s * baz
        return t, nx / r, ny / r, nz / r
    if y <= 0.0:
        return _sphere_hit(ox, oy, oz, dx, dy, dz, ax, ay, az, r)
    return _sphere_hit(ox, oy, oz, dx, dy, dz, bx, by, bz, r)


@njit(cache=True, nogil=True)
def _cast_capsules(rays, x, y, windows, bounds, starts, ends, radii, t, normals, ids, offset):  # pragma: no cover
    """Each capsule c over the pixels of its window (i0, i1, j0, j1) whose ray's (x, y) lie in its
    bounds (x0, x1, y0, y1): a nearer hit than t written into t, normals, ids (c + offset)."""
    w = x.shape[1]
    for c in range(starts.shape[0]):
        ax, ay, az = starts[c, 0], starts[c, 1], starts[c, 2]
        bx, by, bz = ends[c, 0], ends[c, 1], ends[c, 2]
        r = radii[c]
        for i in range(windows[c, 0], windows[c, 1]):
            for j in range(windows[c, 2], windows[c, 3]):
                if not (bounds[c, 0] <= x[i, j] <= bounds[c, 1] and bounds[c, 2] <= y[i, j] <= bounds[c, 3]):
                    continue
                p = i * w + j
                hit, nx, ny, nz = _capsule_hit(
                    rays[p, 0], rays[p, 1], rays[p, 2], rays[p, 3], rays[p, 4], rays[p, 5], ax, ay, az, bx, by, bz, r
                )
                if hit < t[p]:
                    t[p] = hit
                    normals[p, 0], normals[p, 1], normals[p, 2] = nx, ny, nz
                    ids[p] = c + offset


class CapsuleScene:
    """Capsules (starts, ends: (C, 3) world m; radii: (C,) m; a sphere: start = end) as a scene
    `ray_cast_depth` casts into beside Open3D's (`cast_into`); geometry id = the capsule's index."""

    def __init__(self, starts, ends, radii):
        self.starts = np.ascontiguousarray(starts, dtype=np.float64).reshape(-1, 3)
        self.ends = np.ascontiguousarray(ends, dtype=np.float64).reshape(-1, 3)
        self.radii = np.ascontiguousarray(radii, dtype=np.float64).reshape(-1)

    @classmethod
    def of_primitives(cls, primitives) -> CapsuleScene:
        """From `planner.io.synth.primitives.Capsule` and `Sphere` objects."""
        starts = [p.centre if hasattr(p, "centre") else p.start for p in primitives]
        ends = [p.centre if hasattr(p, "centre") else p.end for p in primitives]
        return cls(np.array(starts).reshape(-1, 3), np.array(ends).reshape(-1, 3), [p.radius for p in primitives])

    def image_bounds(self, sensor: Sensor) -> np.ndarray:
        """(C, 4) x0, x1, y0, y1: each capsule's bounds in ``sensor``'s normalised image plane (its
        bounding box's corners projected; the whole plane where a corner is within 1 cm of the
        camera's plane or behind it)."""
        pose = sensor.transform_sensor_to_world
        lo = np.minimum(self.starts, self.ends) - self.radii[:, None]
        hi = np.maximum(self.starts, self.ends) + self.radii[:, None]
        pick = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=bool)  # (8, 3)
        corners = np.where(pick[None], hi[:, None, :], lo[:, None, :])  # (C, 8, 3)
        camera = (corners - pose[:3, 3]) @ pose[:3, :3]
        z = camera[..., 2]
        near = (z <= 0.01).any(axis=1)
        z = np.where(z > 0.01, z, 1.0)
        u, v = camera[..., 0] / z, camera[..., 1] / z
        out = np.stack([u.min(axis=1), u.max(axis=1), v.min(axis=1), v.max(axis=1)], axis=1)
        out[near] = (-np.inf, np.inf, -np.inf, np.inf)
        return out

    def cast_into(self, sensor: Sensor, rays, x, y, jitter_px: float, t, normals, ids, offset: int) -> None:
        """Write the capsules' hits of ``rays`` (H·W, 6) float32 (their normalised image
        coordinates x, y: (H, W)) where nearer than ``t`` (H·W,) into t, normals (H·W, 3) and ids
        (H·W,) (+ ``offset``); ``jitter_px``: the largest lateral jitter in the frame, pixels."""
        if not len(self.radii):
            return
        bounds = self.image_bounds(sensor)
        h, w = x.shape
        margin = jitter_px + 1.0
        with np.errstate(invalid="ignore"):
            j0 = np.clip(np.floor(sensor.fx * bounds[:, 0] + sensor.cx - margin), 0, w)
            j1 = np.clip(np.ceil(sensor.fx * bounds[:, 1] + sensor.cx + margin) + 1, 0, w)
            i0 = np.clip(np.floor(sensor.fy * bounds[:, 2] + sensor.cy - margin), 0, h)
            i1 = np.clip(np.ceil(sensor.fy * bounds[:, 3] + sensor.cy + margin) + 1, 0, h)
        windows = np.stack([i0, i1, j0, j1], axis=1).astype(np.int64)
        _cast_capsules(rays, x, y, windows, bounds, self.starts, self.ends, self.radii, t, normals, ids, offset)
