"""The Kinect V2 depth model: axial noise by distance and incidence, and a depth frame ray cast
from the primitives through the sensor's pixel rays (`planner.cell.pinhole_camera`, the one
camera model; back-project a frame with its `back_project`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from planner.cell.pinhole_camera import normalised_pixels
from planner.cell.scene_spec import Sensor


@dataclass(frozen=True)
class KinectNoise:
    """Kinect V2 noise parameters (module docstring). ``enabled`` False: exact depths."""

    #: False: exact depths (the range limits still apply).
    enabled: bool = True
    #: px, σ of each pixel ray's lateral jitter (0: none).
    lateral_px: float = 1.6
    #: degrees of incidence beyond which a surface gives no return.
    grazing_deg: float = 80.0
    #: pixels at a depth edge may return a depth between the two sides (mixed pixels).
    flying_pixels: bool = True
    #: the chance an edge pixel becomes a flying pixel.
    flying_probability: float = 0.5
    #: m, the smallest depth jump in a pixel's 3 × 3 neighbourhood that makes an edge (or 3 % of the depth, if larger).
    flying_jump_m: float = 0.03
    #: m, the depth step a reported depth is rounded to (0: none).
    quantization_m: float = 0.001


def axial_sigma(z, theta):
    """Axial noise σ_z in metres for depth z (m) and incidence angle θ (rad), Fankhauser et al.
    2015: σ_z[mm] = 1.5 − 0.5 z + 0.3 z² + 0.1 z^1.5 θ² / (π/2 − θ)². Broadcasts."""
    z = np.asarray(z, dtype=np.float64)
    theta = np.minimum(np.asarray(theta, dtype=np.float64), math.pi / 2 - 1e-6)
    sigma_mm = (
        1.5 - 0.5 * z + 0.3 * z**2 + 0.1 * np.power(np.maximum(z, 0.0), 1.5) * theta**2 / (math.pi / 2 - theta) ** 2
    )
    return sigma_mm * 1e-3


@dataclass(frozen=True)
class DepthFrame:
    """One sensor's measurement. depth: (H, W) float64 m, 0 = no return (after quantisation when
    the noise has one); geometry: (H, W) int64 id of the mesh each pixel's ray hit (−1 = none), for
    tests and ground truth; flying: (H, W) bool, the pixels made flying pixels."""

    sensor: Sensor
    depth: np.ndarray
    geometry: np.ndarray
    flying: np.ndarray

    def depth_mm(self) -> np.ndarray:
        """(H, W) uint16 depth in millimetres, 0 = no return (the driver's depth image)."""
        return np.round(self.depth * 1000.0).astype(np.uint16)


@njit(cache=True, nogil=True)
def _rays_kernel(x, y, rotation, eye, rays):
    """rays[i, j] = (eye, x·R[:, 0] + y·R[:, 1] + R[:, 2]) (camera-frame z = 1), float32."""
    h, w = x.shape
    for i in range(h):
        for j in range(w):
            for k in range(3):
                rays[i, j, k] = eye[k]
                rays[i, j, 3 + k] = x[i, j] * rotation[k, 0] + y[i, j] * rotation[k, 1] + rotation[k, 2]


@njit(cache=True, nogil=True)
def _kinect_kernel(
    t,
    normals,
    rays,
    x0,
    y0,
    rotation,
    jitter,
    grazing_cos,
    flying_on,
    flying_probability,
    flying_jump,
    quantization,
    min_range,
    max_range,
    fly_draw,
    fly_mix,
    axial,
    depth,
    flying,
    computed,
):
    """The Kinect V2 model per pixel (module docstring), in two passes over the pixels ``computed``.

    t: (H, W) hit distance = depth along the jittered ray (inf: no hit); normals: (H, W, 3) of the
    hit triangles; rays: the jittered rays; x0, y0: the pixels' own normalised coordinates;
    computed: (H, W) bool, the pixels computed (all, or a `PixelSubset`'s cast pixels); the others
    are no return. Writes depth (m, 0 = no return) and flying (bool). The pixels are visited row
    by row (no flat index divided per pixel) and z^1.5 of σ_z (`axial_sigma`) is z·√z: the two
    took half the kernel's time."""
    h, w = t.shape
    z = np.full((h, w), np.inf)
    theta = np.zeros((h, w))
    usable = np.zeros((h, w), dtype=np.bool_)  # a hit that is not at grazing incidence
    half_pi = 0.5 * np.pi
    r00, r01, r02 = rotation[0, 0], rotation[0, 1], rotation[0, 2]
    r10, r11, r12 = rotation[1, 0], rotation[1, 1], rotation[1, 2]
    r20, r21, r22 = rotation[2, 0], rotation[2, 1], rotation[2, 2]
    for i in range(h):
        for j in range(w):
            depth[i, j] = 0.0
            flying[i, j] = False
            tij = t[i, j]
            if not computed[i, j] or not np.isfinite(tij):
                continue
            nx, ny, nz = normals[i, j, 0], normals[i, j, 1], normals[i, j, 2]
            dx, dy, dz = rays[i, j, 3], rays[i, j, 4], rays[i, j, 5]
            facing = nx * dx + ny * dy + nz * dz
            cosine = abs(facing) / np.sqrt(dx * dx + dy * dy + dz * dz)
            theta[i, j] = np.arccos(min(cosine, 1.0))
            zij = tij
            if jitter:  # the pixel's own ray on the tangent plane of the surface the jittered ray hit
                ox = x0[i, j] * r00 + y0[i, j] * r01 + r02
                oy = x0[i, j] * r10 + y0[i, j] * r11 + r12
                oz = x0[i, j] * r20 + y0[i, j] * r21 + r22
                own = nx * ox + ny * oy + nz * oz
                if abs(own) > 1e-6:
                    candidate = tij * facing / own
                    if abs(candidate - tij) < 0.1 * tij:
                        zij = candidate
            z[i, j] = zij
            usable[i, j] = cosine >= grazing_cos
    for i in range(h):
        for j in range(w):
            if not usable[i, j]:
                continue
            zij, angle = z[i, j], theta[i, j]
            if flying_on:
                low, high = np.inf, -np.inf
                for a in range(max(i - 1, 0), min(i + 2, h)):
                    for b in range(max(j - 1, 0), min(j + 2, w)):
                        v = z[a, b]
                        if np.isfinite(v):
                            low = min(low, v)
                            high = max(high, v)
                jump = high - low
                if jump > max(flying_jump, 0.03 * zij) and fly_draw[i, j] < flying_probability:
                    zij = low + fly_mix[i, j] * jump
                    angle = 0.0
                    flying[i, j] = True
            angle = min(angle, half_pi - 1e-6)
            sigma_mm = (
                1.5 - 0.5 * zij + 0.3 * zij * zij + 0.1 * zij * np.sqrt(zij) * angle * angle / (half_pi - angle) ** 2
            )
            zij += axial[i, j] * sigma_mm * 1e-3
            if quantization > 0:
                zij = np.round(zij / quantization) * quantization
            if zij >= min_range and zij <= max_range:
                depth[i, j] = zij
            else:
                depth[i, j] = 0.0
                flying[i, j] = False


@dataclass(frozen=True, eq=False)
class PixelSubset:
    """The pixels of an image wanted (`ray_cast_depth`'s ``pixels``): ``wanted`` (H, W) bool, and
    ``cast`` (P,) int64 the flat indices of them and their 8 neighbours (`dilated`), the rays
    cast. Build it once per sensor (`pixel_subset`) where many frames share it."""

    wanted: np.ndarray
    cast: np.ndarray
    #: (H, W) bool, the pixels ``cast`` as a mask
    computed: np.ndarray


def pixel_subset(wanted: np.ndarray) -> PixelSubset:
    """The `PixelSubset` of a (H, W) bool mask."""
    wanted = np.asarray(wanted, dtype=bool)
    computed = dilated(wanted)
    return PixelSubset(wanted, np.flatnonzero(computed), computed)


def dilated(pixels: np.ndarray) -> np.ndarray:
    """(H, W) bool: ``pixels`` and their 8 neighbours (the Kinect model's 3 × 3 neighbourhood)."""
    pixels = np.asarray(pixels, dtype=bool)
    out = pixels.copy()
    out[1:, :] |= pixels[:-1, :]
    out[:-1, :] |= pixels[1:, :]
    grown = out.copy()
    grown[:, 1:] |= out[:, :-1]
    grown[:, :-1] |= out[:, 1:]
    return grown


SCENE_ID_STRIDE = 1_000_000  # geometry ids of scene i of `ray_cast_depth` start at i times this


def _in_boxes(sensor: Sensor, x: np.ndarray, y: np.ndarray, boxes) -> np.ndarray:
    """(P,) bool: the rays of normalised image coordinates (x, y) (P,) that can meet one of
    ``boxes`` [(lo (3,), hi (3,)) world m]: inside the image-plane bounds of a box's projected
    corners (all True where a box reaches behind the camera's near plane, 1 cm)."""
    pose = sensor.transform_sensor_to_world
    keep = np.zeros(x.shape, dtype=bool)
    for lo, hi in boxes:
        corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
        camera = (corners - pose[:3, 3]) @ pose[:3, :3]
        if (camera[:, 2] <= 0.01).any():
            return np.ones(x.shape, dtype=bool)
        u, v = camera[:, 0] / camera[:, 2], camera[:, 1] / camera[:, 2]
        keep |= (x >= u.min()) & (x <= u.max()) & (y >= v.min()) & (y <= v.max())
    return keep


def _cast(raycasters, bounds, sensor: Sensor, rays: np.ndarray, x: np.ndarray, y: np.ndarray, cast, jitter_px=0.0):
    """(t (H·W,) float32, normals (H·W, 3) float32, ids (H·W,) int64) of ``rays`` (H·W, 6): the
    nearest hit of the scenes ``raycasters`` (ids of scene i offset by i·`SCENE_ID_STRIDE`),
    scene i asked only for the rays that can meet its ``bounds[i]`` (boxes, or None: every ray;
    `_in_boxes`; x, y: (H, W) the rays' normalised image coordinates); only the rays ``cast``
    (flat indices, None: all) are cast, the others miss. A scene with ``cast_into``
    (`planner.io.synth.capsule_caster.CapsuleScene`) casts itself into the image (``jitter_px``:
    the rays' largest lateral jitter, pixels), wherever the other scenes' hits are farther."""
    import open3d as o3d

    n = len(rays)
    every = cast is None or len(cast) == n  # every ray: no gathering
    index = np.arange(n) if cast is None else np.asarray(cast)
    t = np.full(n, np.inf, dtype=np.float32)
    normals = np.zeros((n, 3), dtype=np.float32)
    ids = np.full(n, -1, dtype=np.int64)
    for i, raycaster in enumerate(raycasters):
        if hasattr(raycaster, "cast_into"):  # an analytic scene
            raycaster.cast_into(sensor, rays, x, y, jitter_px, t, normals, ids, i * SCENE_ID_STRIDE)
            continue
        boxes = bounds[i] if bounds is not None else None
        if every and boxes is None:
            chosen = None
            asked = rays
        else:
            chosen = (
                index if boxes is None else index[_in_boxes(sensor, x.reshape(-1)[index], y.reshape(-1)[index], boxes)]
            )
            if not len(chosen):
                continue
            asked = rays[chosen]
        # open3d's stub lists no defaults for Tensor's dtype and device (None at run time: the array's)
        hit = raycaster.cast_rays(o3d.core.Tensor(asked))  # pyright: ignore[reportCallIssue]
        ti = hit["t_hit"].numpy()
        if chosen is None and i == 0:  # the first scene, every ray: its hits as they are
            t, normals = ti, hit["primitive_normals"].numpy()
            ids = hit["geometry_ids"].numpy().astype(np.int64)
            continue
        if chosen is None:
            nearer = ti < t
            np.copyto(t, ti, where=nearer)
            np.copyto(normals, hit["primitive_normals"].numpy(), where=nearer[:, None])
            np.copyto(ids, hit["geometry_ids"].numpy().astype(np.int64) + i * SCENE_ID_STRIDE, where=nearer)
            continue
        nearer = ti < t[chosen]
        at = chosen[nearer]
        t[at] = ti[nearer]
        normals[at] = hit["primitive_normals"].numpy()[nearer]
        ids[at] = hit["geometry_ids"].numpy().astype(np.int64)[nearer] + i * SCENE_ID_STRIDE
    return t, normals, ids


def ray_cast_depth(
    raycaster,
    sensor: Sensor,
    noise: KinectNoise | None = None,
    rng: np.random.Generator | None = None,
    pixels: np.ndarray | PixelSubset | None = None,
    bounds=None,
) -> DepthFrame:
    """Ray cast one sensor's depth image with the Kinect V2 model (module docstring).

    raycaster: an ``open3d.t.geometry.RaycastingScene`` of the workcell's meshes, or a sequence
    of them (each pixel sees the nearest hit of any: a fixed scene built once and a moving one
    per frame give the depths of one scene of both); an element may be an analytic scene
    (`planner.io.synth.capsule_caster.CapsuleScene`: exact capsules and spheres).
    noise: None or ``enabled = False`` gives exact depths (range limits still apply).
    pixels: (H, W) bool, the pixels wanted (None: all). Only they and their 8 neighbours are ray
    cast (the flying-pixel test reads the 3 × 3 neighbourhood); every random stream is drawn for
    the whole image as without it, so a wanted pixel's depth is the one the whole image gives
    it, to the bit. The other pixels are no return (0).
    bounds: per raycaster the world boxes [(lo (3,), hi (3,))] that hold all of its geometry, or
    None (anywhere): a scene is asked only for the rays that can meet its boxes (the same hits,
    fewer rays: a moving person's scene).
    """

    noisy = noise is not None and noise.enabled
    if noisy and rng is None:
        raise ValueError("ray_cast_depth: a noisy capture needs a seeded rng")
    x0, y0 = normalised_pixels(sensor, dtype=np.float32)
    x, y, shape = x0, y0, x0.shape
    jitter_px = 0.0
    if noisy:  # always draw every stream, so a flag change does not shift the others
        assert noise is not None and rng is not None  # what noisy means, and checked above
        jitter_u = rng.standard_normal(shape, dtype=np.float32)
        jitter_v = rng.standard_normal(shape, dtype=np.float32)
        fly_draw, fly_mix = rng.random(shape, dtype=np.float32), rng.random(shape, dtype=np.float32)
        axial = rng.standard_normal(shape, dtype=np.float32)
        x = x + jitter_u * np.float32(noise.lateral_px / sensor.fx)
        y = y + jitter_v * np.float32(noise.lateral_px / sensor.fy)
        jitter_px = float(max(np.abs(jitter_u).max(), np.abs(jitter_v).max())) * noise.lateral_px
    pose = sensor.transform_sensor_to_world
    rotation = np.ascontiguousarray(pose[:3, :3], dtype=np.float32)
    rays = np.empty(shape + (6,), dtype=np.float32)
    _rays_kernel(x, y, rotation, pose[:3, 3].astype(np.float32), rays)
    casters = list(raycaster) if isinstance(raycaster, (list, tuple)) else [raycaster]
    subset = pixel_subset(np.asarray(pixels).reshape(shape)) if isinstance(pixels, np.ndarray) else pixels
    flat = _cast(
        casters,
        bounds,
        sensor,
        rays.reshape(-1, 6),
        x,
        y,
        None if subset is None else subset.cast,
        jitter_px,
    )
    t, normals, ids = flat[0].reshape(shape), flat[1].reshape(shape + (3,)), flat[2].reshape(shape)
    depth = np.empty(shape)
    flying = np.empty(shape, dtype=bool)
    if noisy:
        assert noise is not None
        _kinect_kernel(
            t,
            normals,
            rays,
            x0,
            y0,
            rotation,
            noise.lateral_px > 0,
            math.cos(math.radians(noise.grazing_deg)),
            noise.flying_pixels,
            noise.flying_probability,
            noise.flying_jump_m,
            noise.quantization_m,
            sensor.min_range,
            sensor.max_range,
            fly_draw,
            fly_mix,
            axial,
            depth,
            flying,
            np.ones(shape, dtype=bool) if subset is None else subset.computed,
        )
    else:
        z = t.astype(np.float64)
        depth = np.where(np.isfinite(z) & (z >= sensor.min_range) & (z <= sensor.max_range), z, 0.0)
        flying[:] = False
    ids[depth <= 0] = -1
    if subset is not None:
        depth[~subset.wanted], ids[~subset.wanted], flying[~subset.wanted] = 0.0, -1, False
    return DepthFrame(sensor, depth, ids, flying)
