"""Simulated Kinect V2 captures of a workcell (paper sec. 7.1: four Kinect V2 around a table).

Meshes (table, structure, target, UR10, people's arms, heads and shoulders, tools) are ray cast
with Open3D's ``RaycastingScene`` from pinhole depth sensors. `demo_scene` (the built-in demo)
uses the noise-free `capture`; the datasets use `simulate`, which adds the Kinect V2 noise model
and fuses the four sensors as the paper does with OctoMap (sec. 7).

Kinect V2 model (`KinectNoise`, `render_depth`, per-pixel numba kernel; Fankhauser et al. 2015, "Kinect v2 for mobile
robot navigation: evaluation and modeling")
-----------------------------------------------------------------------------------------------
* 512 × 424 px, fx = fy = 365 px (70.6° × 60°), range 0.5–4.5 m on the depth z (not the ray
  length); outside it, "no return" (depth 0, as the driver reports it).
* **Lateral noise**: each pixel samples the scene through a ray jittered by N(0, σ_L²) px in u
  and v, σ_L = 1.6 px: the jittered ray decides which surface the pixel sees, and the depth is
  where the pixel's own ray meets that surface's tangent plane. So silhouettes jitter by σ_L at
  depth edges (where Fankhauser et al. measured the lateral noise), while a continuous surface
  gets no extra off-surface spread (the axial term already grows with the incidence angle).
* **Axial noise** on the depth z: σ_z[mm] = 1.5 − 0.5·z + 0.3·z² + 0.1·z^1.5·θ²/(π/2 − θ)²
  (z in m, θ the incidence angle between the ray and the surface normal), Gaussian.
* **No return at grazing incidence**: θ > ``grazing_deg`` (80°; the model's σ_z grows without
  bound towards 90°, real sensors return nothing there).
* **Flying pixels** (time-of-flight mixing at depth discontinuities): a pixel whose 3 × 3
  neighbourhood spans a depth jump larger than max(``flying_jump_m``, 3 % of its depth) is an
  edge pixel (unless its own surface is at grazing incidence: a steep depth gradient is no
  edge); with probability ``flying_probability`` it reports a depth uniformly between the near
  and the far side of the jump, i.e. a point in mid-air.
* **Quantisation**: depth in whole millimetres (uint16), like the driver's depth image.
* **Seeded**: the random stream of a sensor is ``numpy.random.default_rng([seed, frame, k])``
  for sensor k, so a build is reproducible and independent of the order of work.

Fusion (`fuse`; the paper fuses the sensors with OctoMap, which filters their noise)
-----------------------------------------------------------------------------------------------
1. back-project each depth image and transform into the workcell (world) frame;
2. crop to the workcell box;
3. self-filter: drop points within ``self_filter_padding`` (3 cm) of the robot's meshes (the arm
   is in the sensors' view but is no occluder of its own camera; robot_self_filter does this);
4. downsample each sensor's cloud on the voxel map's own grid (cell = ``downsample``, default the
   voxel size, anchored at the workcell's min corner, the map's floor((p − o)·(1/size))): one
   centroid per occupied cell, nudged 1 µm inside it, so the seen voxels of the downsampled cloud
   are exactly those of the full one (OctoMap's occupied cells, as the paper's fused cloud);
5. free-space carving: drop a point of sensor A when another sensor B measured beyond it (by
   more than ``carve_margin``, 3 cm) over the whole 3 × 3 neighbourhood of the pixel it projects
   to — the point lies in B's free space, where OctoMap's miss updates would clear its voxel.
   This removes most flying pixels; no return around the pixel is no evidence;
6. outlier removal: drop points whose cell has fewer than ``outlier_min_neighbours`` (3) occupied
   cells among its 26 neighbours in the union of all sensors (a radius outlier filter on the map
   grid: isolated specks go, surfaces and 1 cm thin tools stay).
Downsampling comes before the outlier steps (not after): on the raw clouds a near surface is
10–20× denser than a far one, which skews any neighbour statistics, and the steps run on ~5×
fewer points. The per-sensor clouds stay tied to their sensor (the voxel map's rays start there).

Simulator spec ``dnbv-synth/1`` (TOML or JSON; lengths in m, world frame: table top z = 0, +z up,
origin under the robot base; * = required)
-----------------------------------------------------------------------------------------------
    schema*       "dnbv-synth/1"
    name*         scene name
    kind*         "captured" (occlusion only from the clouds) | "simulated" (views forced
                  occluded by ``occlude``, the paper's manually occluded extreme cases)
    description*  the occlusion intent in words
    seed*         integer ≥ 0 (noise random stream)
    target        [0.25, 0.05, 0.03]  the target point (centre of an 8 × 8 × 6 cm box on the table)
    workcell      {min [-0.95, -0.75, -0.02], max [0.95, 0.75, 1.0]}  voxel-map bounds
    voxel_size    0.01
    occlude       []   1-based views forced occluded (copied to the scene's ``occlude``)
    sensors       default: four Kinect V2 on the structure's corners (±0.95, ±0.75, 1.3) looking
                  at the target; else [{name*, pose (4×4 world ← sensor, OpenCV axes) or eye* +
                  look_at*, width 512, height 424, fx 365, fy 365, cx, cy, min_range 0.5,
                  max_range 4.5}]
    noise         {enabled true, lateral_px 1.6, grazing_deg 80, flying_pixels true,
                   flying_probability 0.5, flying_jump_m 0.03, quantization_m 0.001}
    fusion        {downsample (voxel_size), self_filter_padding 0.03, carve_margin 0.03,
                   outlier_min_neighbours 3}   (0 turns a step off)
    robot         {visible true, park_height 0.8}  the UR10 (default mount: 1.4 m above the
                  table centre) parked with its camera park_height above the target, looking
                  down, outside the dome; it is in the captures and removed by the self-filter (its
                  joints are noted in the scene: notes.arm_joints, rad)
    intent        {occluded [], free [], min_occluded, max_occluded, symmetric false,
                   components}  what the occlusion (m0 = 3) must look like; checked by the
                  tests (`planner.io.datasets.check_intent`), reported by `dnbv datasets list`
    obstacles     [{kind*, name*, ...}] (names unique), kinds:
        arm       points* [[shoulder], [elbow], [wrist], [fingertips]] (2–5 points), radii
                  (one per segment; default 0.05 upper arm, 0.04 forearm, 0.035 hand)
        person    position* [x, y] where they stand, facing* [dx, dy] (towards the table),
                  shoulder_height 0.45 (above the table top), shoulder_width 0.40,
                  head_radius 0.10, lean 0 (m the shoulders lean forward over the table);
                  left_arm / right_arm [[elbow], [wrist], [fingertips]] (optional; the
                  shoulder is the person's; left = the facing direction turned +90° about z)
        tool      grip* [x, y, z], tip* [x, y, z], radius 0.006, handle_length 0.12,
                  handle_radius 0.016   (a long instrument: handle at the grip, shaft to the tip)
        capsule   start*, end*, radius*      sphere  centre*, radius*      box  min*, max*
    An obstacle that lies entirely outside the workcell is an error (a typo in a coordinate).

Sequence spec ``dnbv-synth-sequence/1``: the fields above except kind, occlude, intent and
obstacles, plus
    rate_hz 30, frames_between 14 (in-between frames per keyframe interval, ≥ 10),
    paper_starts [11, 3, 22], start_roles ["free", "occluded", "free"] (at the first keyframe),
    keyframes* [{key*, description*, intent {...}, obstacles* [...]}] (≥ 2; every keyframe has
    the same obstacle names and kinds). Frame j·(frames_between + 1) is keyframe j; between two
    keyframes every number of every obstacle is interpolated with smoothstep s = 3t² − 2t³
    (positions and velocities continuous; the arms pause at the keyframes).
"""

from __future__ import annotations

import copy
import hashlib
import math
import threading
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from planner.base.errors import InputError
from planner.cell.robot import CAMERA_BODY_MAX_IN_CAMERA, CAMERA_BODY_MIN_IN_CAMERA, RobotMount, default_mount
from planner.cell.scene_spec import Cloud, DomeSettings, Fields, Scene, Sensor, read_spec_file, read_workcell
from planner.core.occluder_projection import ProjectionSettings
from planner.perception.fusion import FusionSettings, fuse

SYNTH_SCHEMA = "dnbv-synth/1"
SEQUENCE_SPEC_SCHEMA = "dnbv-synth-sequence/1"

DEFAULT_TARGET = (0.25, 0.05, 0.03)
DEFAULT_WORKCELL_MIN = (-0.95, -0.75, -0.02)
DEFAULT_WORKCELL_MAX = (0.95, 0.75, 1.0)
TABLE_MIN, TABLE_MAX = (-0.8, -0.6, -0.05), (0.8, 0.6, 0.0)
FLOOR_Z = -0.75
POST_XY = (1.0, 0.8)  # the structure's corner posts; the sensors hang just inside them
ARM_RADII = (0.05, 0.04, 0.035, 0.03)


def look_at(eye_in_world, target_in_world, up_in_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) world ← sensor for a sensor at ``eye`` looking at ``target`` (OpenCV axes:
    +z optical axis, +x right, +y down in the image)."""
    eye, target = np.asarray(eye_in_world, float), np.asarray(target_in_world, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_in_world, float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, y, z])
    pose[:3, 3] = eye
    return pose


# ---------------------------------------------------------------- primitives


@dataclass(frozen=True)
class Capsule:
    """A capsule from ``start`` to ``end`` (world, m) of ``radius`` m: a forearm, a finger, a tool."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Box:
    """An axis-aligned box, world frame, metres."""

    minimum: tuple[float, float, float]
    maximum: tuple[float, float, float]


@dataclass(frozen=True)
class Sphere:
    """A sphere (a head), world frame, metres."""

    centre: tuple[float, float, float]
    radius: float


def capsule_mesh(capsule: Capsule):
    import open3d as o3d

    start, end = np.asarray(capsule.start, float), np.asarray(capsule.end, float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=capsule.radius, height=max(length, 1e-6), resolution=24)
    # Cylinder is along +z centred at the origin: rotate +z onto the axis, move to the midpoint.
    from planner.core.dome import rotation_z_to

    mesh.rotate(rotation_z_to(axis if length > 0 else np.array([0, 0, 1.0])), center=(0, 0, 0))
    mesh.translate((start + end) / 2)
    for point in (start, end):
        cap = o3d.geometry.TriangleMesh.create_sphere(radius=capsule.radius, resolution=12)
        cap.translate(point)
        mesh += cap
    return mesh


def box_mesh(box: Box):
    import open3d as o3d

    lo, hi = np.asarray(box.minimum, float), np.asarray(box.maximum, float)
    mesh = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
    mesh.translate(lo)
    return mesh


def sphere_mesh(sphere: Sphere):
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=sphere.radius, resolution=16)
    mesh.translate(np.asarray(sphere.centre, float))
    return mesh


def primitive_mesh(primitive):
    if isinstance(primitive, Capsule):
        return capsule_mesh(primitive)
    if isinstance(primitive, Sphere):
        return sphere_mesh(primitive)
    return box_mesh(primitive)


def primitive_bounds(primitive) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (min (3,), max (3,)) of a primitive, world, m."""
    if isinstance(primitive, Capsule):
        ends = np.array([primitive.start, primitive.end], float)
        return ends.min(axis=0) - primitive.radius, ends.max(axis=0) + primitive.radius
    if isinstance(primitive, Sphere):
        centre = np.asarray(primitive.centre, float)
        return centre - primitive.radius, centre + primitive.radius
    return np.asarray(primitive.minimum, float), np.asarray(primitive.maximum, float)


def capture(meshes, sensor: Sensor) -> np.ndarray:
    """(N, 3) world points where the sensor's pixel rays hit ``meshes`` within its range (no noise)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    transform_world_to_sensor = np.linalg.inv(sensor.transform_sensor_to_world)
    # open3d's stub lists no defaults for Tensor's dtype and device (None at run time: the array's)
    rays = scene.create_rays_pinhole(
        o3d.core.Tensor(sensor.intrinsic_matrix()),  # pyright: ignore[reportCallIssue]
        o3d.core.Tensor(transform_world_to_sensor),  # pyright: ignore[reportCallIssue]
        sensor.width,
        sensor.height,
    )
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy().reshape(-1)
    rays_np = rays.numpy().reshape(-1, 6)
    hits = np.isfinite(t)
    points = rays_np[hits, :3] + t[hits, None] * rays_np[hits, 3:]
    depth = (points - sensor.origin_in_world) @ sensor.transform_sensor_to_world[:3, 2]
    return points[(depth >= sensor.min_range) & (depth <= sensor.max_range)]


def corner_sensors(
    target_in_world, half_x: float = 0.95, half_y: float = 0.75, height: float = 1.3, stride: int = 1
) -> tuple[Sensor, ...]:
    """Four Kinect V2-like sensors (512 × 424 px, fx = fy = 365 px) on the workcell's corners,
    looking at the target. ``stride`` > 1 keeps every stride-th pixel (fewer points)."""
    target = np.asarray(target_in_world, float)
    sensors = []
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)], start=1):
        eye = np.array([sx * half_x, sy * half_y, height])  # the structure's corners, table-centred
        w, h = 512 // stride, 424 // stride
        sensors.append(
            Sensor(
                name=f"kinect_{k}",
                transform_sensor_to_world=look_at(eye, target),
                width=w,
                height=h,
                fx=365.0 / stride,
                fy=365.0 / stride,
                cx=(w - 1) / 2,
                cy=(h - 1) / 2,
            )
        )
    return tuple(sensors)


def demo_scene(stride: int = 1) -> Scene:
    """The built-in demo: a table (top at z = 0), a small target box, one arm reaching over the
    top of the target from the −x side, seen by four corner sensors. Built in code, no files,
    noise-free (`capture`), ≈1 s: the datasets (`planner.io.datasets`) are the noisy captures.

    The target is 0.25 m off the robot base's axis (the UR10 hangs over the table centre): right
    below the base every view tilted less than ≈12° is out of reach (the wrist offset d4), while
    here three views are, as in the paper (sec. 7.3)."""
    target = np.array(DEFAULT_TARGET)
    table = Box(TABLE_MIN, TABLE_MAX)
    target_box = Box(tuple(target + [-0.04, -0.04, -0.03]), tuple(target + [0.04, 0.04, 0.03]))
    arm = [  # shoulder at the table's −x edge, hand just past the target
        Capsule(tuple(target + [-0.80, 0.05, 0.47]), tuple(target + [-0.40, 0.02, 0.39]), 0.05),  # upper arm
        Capsule(tuple(target + [-0.40, 0.02, 0.39]), tuple(target + [-0.02, 0.00, 0.33]), 0.04),  # forearm
        Capsule(tuple(target + [-0.02, 0.00, 0.33]), tuple(target + [0.08, 0.00, 0.31]), 0.035),  # hand
    ]
    meshes = [box_mesh(table), box_mesh(target_box)] + [capsule_mesh(c) for c in arm]
    sensors = corner_sensors(target, stride=stride)
    workcell_min, workcell_max = np.array([-0.8, -0.6, -0.02]), np.array([0.8, 0.6, 1.0])
    clouds = []
    for sensor in sensors:
        points = capture(meshes, sensor)
        inside = np.all((points >= workcell_min) & (points <= workcell_max), axis=1)
        clouds.append(Cloud(points[inside], sensor.name, f"demo:{sensor.name}"))
    return Scene(
        name="demo",
        target_in_world=target,
        table_normal=np.array([0.0, 0.0, 1.0]),
        dome=DomeSettings(),
        projection=ProjectionSettings(),
        workcell_min=workcell_min,
        workcell_max=workcell_max,
        voxel_size=0.01,
        sensors=sensors,
        clouds=tuple(clouds),
        mount=default_mount(),
        notes={
            "made_by": "planner.io.synth.kinect_simulator.demo_scene",
            "occlusion": "one arm over the top of the target from -x",
        },
    )


# ---------------------------------------------------------------- Kinect V2 model


@dataclass(frozen=True)
class KinectNoise:
    """Kinect V2 noise parameters (module docstring). ``enabled`` False: exact depths."""

    enabled: bool = True
    lateral_px: float = 1.6
    grazing_deg: float = 80.0
    flying_pixels: bool = True
    flying_probability: float = 0.5
    flying_jump_m: float = 0.03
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


@lru_cache(maxsize=32)
def _normalised_pixels(width: int, height: int, fx: float, fy: float, cx: float, cy: float):
    """(H, W) float32 x = (u − cx)/fx and y = (v − cy)/fy of the pixel centres (read-only)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y = ((u - cx) / fx).astype(np.float32), ((v - cy) / fy).astype(np.float32)
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def _pixels_of(sensor: Sensor):
    return _normalised_pixels(
        sensor.width, sensor.height, float(sensor.fx), float(sensor.fy), float(sensor.cx), float(sensor.cy)
    )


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
):
    """The Kinect V2 model per pixel (module docstring), in three passes over the image.

    t: (H, W) hit distance = depth along the jittered ray (inf: no hit); normals: (H, W, 3) of the
    hit triangles; rays: the jittered rays; x0, y0: the pixels' own normalised coordinates.
    Writes depth (m, 0 = no return) and flying (bool)."""
    h, w = t.shape
    z = np.empty((h, w))
    theta = np.empty((h, w))
    usable = np.zeros((h, w), dtype=np.bool_)  # a hit that is not at grazing incidence
    half_pi = 0.5 * np.pi
    for i in range(h):
        for j in range(w):
            tij = t[i, j]
            if not np.isfinite(tij):
                z[i, j] = np.inf
                theta[i, j] = 0.0
                continue
            nx, ny, nz = normals[i, j, 0], normals[i, j, 1], normals[i, j, 2]
            dx, dy, dz = rays[i, j, 3], rays[i, j, 4], rays[i, j, 5]
            facing = nx * dx + ny * dy + nz * dz
            cosine = abs(facing) / np.sqrt(dx * dx + dy * dy + dz * dz)
            theta[i, j] = np.arccos(min(cosine, 1.0))
            zij = tij
            if jitter:  # the pixel's own ray on the tangent plane of the surface the jittered ray hit
                ox = x0[i, j] * rotation[0, 0] + y0[i, j] * rotation[0, 1] + rotation[0, 2]
                oy = x0[i, j] * rotation[1, 0] + y0[i, j] * rotation[1, 1] + rotation[1, 2]
                oz = x0[i, j] * rotation[2, 0] + y0[i, j] * rotation[2, 1] + rotation[2, 2]
                own = nx * ox + ny * oy + nz * oz
                if abs(own) > 1e-6:
                    candidate = tij * facing / own
                    if abs(candidate - tij) < 0.1 * tij:
                        zij = candidate
            z[i, j] = zij
            usable[i, j] = cosine >= grazing_cos
    for i in range(h):
        for j in range(w):
            flying[i, j] = False
            if not usable[i, j]:
                depth[i, j] = 0.0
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
            sigma_mm = 1.5 - 0.5 * zij + 0.3 * zij * zij + 0.1 * zij**1.5 * angle * angle / (half_pi - angle) ** 2
            zij += axial[i, j] * sigma_mm * 1e-3
            if quantization > 0:
                zij = np.round(zij / quantization) * quantization
            if zij >= min_range and zij <= max_range:
                depth[i, j] = zij
            else:
                depth[i, j] = 0.0
                flying[i, j] = False


def render_depth(
    raycaster, sensor: Sensor, noise: KinectNoise | None = None, rng: np.random.Generator | None = None
) -> DepthFrame:
    """Ray cast one sensor's depth image with the Kinect V2 model (module docstring).

    raycaster: an ``open3d.t.geometry.RaycastingScene`` of the workcell's meshes.
    noise: None or ``enabled = False`` gives exact depths (range limits still apply).
    """
    import open3d as o3d

    noisy = noise is not None and noise.enabled
    if noisy and rng is None:
        raise ValueError("render_depth: a noisy capture needs a seeded rng")
    x0, y0 = _pixels_of(sensor)
    x, y, shape = x0, y0, x0.shape
    if noisy:  # always draw every stream, so a flag change does not shift the others
        assert noise is not None and rng is not None  # what noisy means, and checked above
        jitter_u = rng.standard_normal(shape, dtype=np.float32)
        jitter_v = rng.standard_normal(shape, dtype=np.float32)
        fly_draw, fly_mix = rng.random(shape, dtype=np.float32), rng.random(shape, dtype=np.float32)
        axial = rng.standard_normal(shape, dtype=np.float32)
        x = x + jitter_u * np.float32(noise.lateral_px / sensor.fx)
        y = y + jitter_v * np.float32(noise.lateral_px / sensor.fy)
    pose = sensor.transform_sensor_to_world
    rotation = np.ascontiguousarray(pose[:3, :3], dtype=np.float32)
    rays = np.empty(shape + (6,), dtype=np.float32)
    _rays_kernel(x, y, rotation, pose[:3, 3].astype(np.float32), rays)
    # open3d's stub lists no defaults for Tensor's dtype and device (None at run time: the array's)
    hit = raycaster.cast_rays(o3d.core.Tensor(rays))  # pyright: ignore[reportCallIssue]
    t = hit["t_hit"].numpy()
    ids = hit["geometry_ids"].numpy().astype(np.int64)
    depth = np.empty(shape)
    flying = np.empty(shape, dtype=bool)
    if noisy:
        assert noise is not None
        _kinect_kernel(
            t,
            hit["primitive_normals"].numpy(),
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
        )
    else:
        z = t.astype(np.float64)
        depth = np.where(np.isfinite(z) & (z >= sensor.min_range) & (z <= sensor.max_range), z, 0.0)
        flying[:] = False
    ids[depth <= 0] = -1
    return DepthFrame(sensor, depth, ids, flying)


def back_project(depth: np.ndarray, sensor: Sensor) -> np.ndarray:
    """(N, 3) float64 world points of a depth image (H, W) in m (0 = no return), row-major pixel order."""
    x, y = _pixels_of(sensor)
    valid = depth > 0
    z = depth[valid]
    pose = sensor.transform_sensor_to_world
    local = np.empty((len(z), 3))
    local[:, 0] = x[valid] * z
    local[:, 1] = y[valid] * z
    local[:, 2] = z
    return local @ pose[:3, :3].T + pose[:3, 3]


# ---------------------------------------------------------------- fusion


# ---------------------------------------------------------------- workcell and robot meshes


def workcell_primitives(target) -> list[tuple[str, object]]:
    """The fixed workcell: floor, table top and legs, the structure (corner posts, top frame, the
    beam holding the robot) and the 8 × 8 × 6 cm target box centred on the target point."""
    target = np.asarray(target, float)
    px, py = POST_XY
    parts: list[tuple[str, object]] = [
        ("floor", Box((-2.5, -2.5, FLOOR_Z - 0.05), (2.5, 2.5, FLOOR_Z))),
        ("table", Box(TABLE_MIN, TABLE_MAX)),
        ("target", Box(tuple(target - [0.04, 0.04, 0.03]), tuple(target + [0.04, 0.04, 0.03]))),
    ]
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (TABLE_MAX[0] - 0.04), sy * (TABLE_MAX[1] - 0.04)
            parts.append(("table_leg", Box((x - 0.03, y - 0.03, FLOOR_Z), (x + 0.03, y + 0.03, TABLE_MIN[2]))))
            parts.append(
                ("post", Box((sx * px - 0.03, sy * py - 0.03, FLOOR_Z), (sx * px + 0.03, sy * py + 0.03, 1.55)))
            )
    parts += [
        ("frame", Box((-px - 0.03, -py - 0.03, 1.5), (px + 0.03, -py + 0.03, 1.55))),
        ("frame", Box((-px - 0.03, py - 0.03, 1.5), (px + 0.03, py + 0.03, 1.55))),
        ("frame", Box((-px - 0.03, -py, 1.5), (-px + 0.03, py, 1.55))),
        ("frame", Box((px - 0.03, -py, 1.5), (px + 0.03, py, 1.55))),
        ("frame", Box((-0.06, -py, 1.42), (0.06, py, 1.5))),  # the beam the UR10 hangs from
    ]
    return parts


@lru_cache(maxsize=16)
def _stl_vertices_faces(path: str) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(Path(path))
    return np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles).copy()


_PARK_LOCK = threading.Lock()
_PARKED: dict = {}  # (mount key, target, park height) -> [(world vertices, faces)], small


def _parked_robot(mount: RobotMount):
    """The private UR10 of the parked-arm geometry (call under ``_PARK_LOCK``)."""
    from planner.cell.robot import UR10

    robot = _PARKED.get(("robot", mount.key())) or UR10(mount)
    _PARKED[("robot", mount.key())] = robot
    return robot


def _parked_joints(robot, target: np.ndarray, park_height: float) -> np.ndarray:
    """(6,) rad: the UR10 with its camera ``park_height`` m above the target, looking down (IK)."""
    position = target + np.array([0.0, 0.0, park_height])
    q, converged, _, _ = robot.solve_view(position, target, robot.home_towards(position))
    if not converged:
        raise InputError(f"robot.park_height {park_height}: the UR10 cannot park its camera there")
    return np.asarray(q, dtype=np.float64)


def parked_joints(mount: RobotMount, target, park_height: float) -> np.ndarray:
    """(6,) rad: the configuration of the parked UR10 the simulated sensors see (`robot_meshes`),
    recorded in a capture's ``notes.arm_joints`` for the self-filter of the live planner."""
    with _PARK_LOCK:
        return _parked_joints(_parked_robot(mount), np.asarray(target, float), float(park_height))


def _parked_robot_geometry(mount: RobotMount, target: np.ndarray, park_height: float) -> list:
    """World-frame (vertices, faces) of the parked UR10's collision meshes and camera body, cached.
    Uses a private UR10 (not planner.cell.robot's shared instance, whose pinocchio Data is not
    thread-safe), under a lock."""
    import open3d as o3d
    import pinocchio as pin

    key = (mount.key(), np.asarray(target, float).tobytes(), float(park_height))
    with _PARK_LOCK:
        if key in _PARKED:
            return _PARKED[key]
        robot = _parked_robot(mount)
        q = _parked_joints(robot, target, park_height)
        pin.updateGeometryPlacements(robot.model, robot.data, robot.collision_model, robot.collision_data, q)
        parts = []
        for index, geometry in enumerate(robot.collision_model.geometryObjects):
            path = str(geometry.meshPath)
            if not path.lower().endswith((".stl", ".dae", ".obj", ".ply")) or not Path(path).is_file():
                continue  # the ee_link box and the table: not drawn
            vertices, faces = _stl_vertices_faces(path)
            pose = mount.transform_base_to_world @ robot.collision_data.oMg[index].homogeneous
            parts.append(((vertices * np.asarray(geometry.meshScale)) @ pose[:3, :3].T + pose[:3, 3], faces))
        low, high = np.array(CAMERA_BODY_MIN_IN_CAMERA), np.array(CAMERA_BODY_MAX_IN_CAMERA)
        body = o3d.geometry.TriangleMesh.create_box(*(high - low))
        body.translate(low)
        body.transform(robot.camera_pose(q))
        parts.append((np.asarray(body.vertices).copy(), np.asarray(body.triangles).copy()))
        _PARKED[key] = parts
        return parts


def robot_meshes(mount: RobotMount, target, park_height: float) -> list:
    """The UR10's collision meshes (URDF STLs) and a 9 × 6 × 6 cm camera body, posed with the
    camera ``park_height`` above the target looking down (world frame, Open3D legacy meshes)."""
    import open3d as o3d

    return [
        o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
        for v, f in _parked_robot_geometry(mount, np.asarray(target, float), park_height)
    ]


def make_raycaster(meshes):
    """An Open3D RaycastingScene of legacy meshes; geometry id i is ``meshes[i]``."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


@dataclass(frozen=True)
class RobotFilter:
    """The robot's meshes for the self-filter: a RaycastingScene (distance queries) and bounds."""

    scene: object
    low: np.ndarray
    high: np.ndarray


def _robot_raycaster(meshes) -> RobotFilter:
    vertices = np.concatenate([np.asarray(m.vertices) for m in meshes])
    return RobotFilter(make_raycaster(meshes), vertices.min(axis=0), vertices.max(axis=0))


# ---------------------------------------------------------------- obstacles


def _point(f: Fields, key: str) -> tuple[float, float, float]:
    x, y, z = f.vector(key)
    return float(x), float(y), float(z)


def _chain(f: Fields, key: str, value, low: int, high: int) -> list[np.ndarray]:
    if not isinstance(value, list) or not low <= len(value) <= high:
        raise f.fail(key, f"a list of {low}–{high} points [x, y, z]", value)
    points = []
    for i, p in enumerate(value):
        try:
            array = np.asarray(p, dtype=np.float64)
        except (TypeError, ValueError):
            array = np.zeros(0)
        if array.shape != (3,) or not np.all(np.isfinite(array)):
            raise f.fail(f"{key}[{i}]", "a point [x, y, z] of finite numbers", p)
        points.append(array)
    return points


def _arm_capsules(points: list[np.ndarray], radii) -> list[Capsule]:
    return [Capsule(tuple(a), tuple(b), float(r)) for a, b, r in zip(points[:-1], points[1:], radii, strict=True)]


def obstacle_primitives(entry, where: str, origin: str) -> tuple[str, list]:
    """(name, primitives) of one obstacle table of a spec (kinds in the module docstring)."""
    f = Fields(entry, where, origin)
    kind, name = f.string("kind"), f.string("name")
    parts: list = []
    if kind == "arm":
        points = _chain(f, "points", f.get("points"), 2, 5)
        radii = f.get("radii", list(ARM_RADII[: len(points) - 1]))
        if (
            not isinstance(radii, list)
            or len(radii) != len(points) - 1
            or not all(isinstance(r, (int, float)) and not isinstance(r, bool) and 0 < r < 0.5 for r in radii)
        ):
            raise f.fail("radii", f"{len(points) - 1} radii in (0, 0.5) m, one per segment", radii)
        parts = _arm_capsules(points, radii)
    elif kind == "person":
        position = f.vector("position", size=2)
        facing = f.vector("facing", size=2)
        if np.linalg.norm(facing) < 1e-9:
            raise f.fail("facing", "a non-zero direction [dx, dy]", facing.tolist())
        facing = facing / np.linalg.norm(facing)
        height = f.number("shoulder_height", 0.45)
        width = f.number("shoulder_width", 0.40, positive=True)
        head = f.number("head_radius", 0.10, positive=True)
        lean = f.number("lean", 0.0)
        left = np.array([-facing[1], facing[0], 0.0])
        forward = np.array([facing[0], facing[1], 0.0])
        centre = np.array([position[0], position[1], height]) + lean * forward
        shoulders = {"left_arm": centre + 0.5 * width * left, "right_arm": centre - 0.5 * width * left}
        parts = [
            Sphere(tuple(centre + [0, 0, 0.17 + head] + 0.03 * forward), head),  # head
            Capsule(tuple(centre), tuple(centre + [0, 0, 0.17]), 0.05),  # neck
            Capsule(tuple(shoulders["left_arm"]), tuple(shoulders["right_arm"]), 0.065),  # shoulders
            Capsule(tuple(centre - [0, 0, 0.12]), (position[0], position[1], FLOOR_Z + 0.55), 0.15),  # torso
        ]
        for side, shoulder in shoulders.items():
            chain = f.get(side, None)
            if chain is not None:
                arm = [shoulder] + _chain(f, side, chain, 1, 4)
                parts += _arm_capsules(arm, ARM_RADII[: len(arm) - 1])
    elif kind == "tool":
        grip, tip = np.asarray(_point(f, "grip")), np.asarray(_point(f, "tip"))
        radius = f.number("radius", 0.006, positive=True)
        handle_length = f.number("handle_length", 0.12, positive=True)
        handle_radius = f.number("handle_radius", 0.016, positive=True)
        axis = tip - grip
        if np.linalg.norm(axis) < 1e-6:
            raise f.fail("tip", "a point different from grip", tip.tolist())
        axis /= np.linalg.norm(axis)
        back = grip - 0.5 * handle_length * axis
        front = grip + 0.5 * handle_length * axis
        parts = [Capsule(tuple(back), tuple(front), handle_radius), Capsule(tuple(front), tuple(tip), radius)]
    elif kind == "capsule":
        parts = [Capsule(_point(f, "start"), _point(f, "end"), f.number("radius", positive=True))]
    elif kind == "sphere":
        parts = [Sphere(_point(f, "centre"), f.number("radius", positive=True))]
    elif kind == "box":
        lo, hi = f.vector("min"), f.vector("max")
        if np.any(hi <= lo):
            raise f.fail("max", "a corner above 'min' on every axis", hi.tolist())
        parts = [Box(tuple(lo), tuple(hi))]
    else:
        raise f.fail("kind", "one of arm, person, tool, capsule, sphere, box", kind)
    f.finish()
    return name, parts


# ---------------------------------------------------------------- specs


@dataclass(frozen=True)
class RobotSettings:
    visible: bool = True
    park_height: float = 0.8


@dataclass(frozen=True)
class SynthSpec:
    """A parsed ``dnbv-synth/1`` spec (or one frame of a sequence spec)."""

    name: str
    kind: str
    description: str
    seed: int
    target: np.ndarray
    workcell_min: np.ndarray
    workcell_max: np.ndarray
    voxel_size: float
    sensors: tuple[Sensor, ...]
    noise: KinectNoise
    fusion: FusionSettings
    robot: RobotSettings
    mount: RobotMount
    occlude: tuple[int, ...]
    intent: dict
    obstacles: tuple[tuple[str, tuple], ...]  # (name, primitives)
    frame: int = 0
    source: str = "<spec>"
    raw_obstacles: tuple = field(default=(), repr=False, compare=False)


@dataclass(frozen=True)
class SequenceSpec:
    """A parsed ``dnbv-synth-sequence/1`` spec; `frame_spec(k)` gives frame k as a SynthSpec."""

    name: str
    description: str
    base: SynthSpec  # common settings (no obstacles)
    rate_hz: float
    frames_between: int
    paper_starts: tuple[int, ...]
    start_roles: tuple[str, ...]
    keyframes: tuple[dict, ...]  # {key, description, intent, obstacles (raw tables)}
    source: str = "<spec>"

    @property
    def n_frames(self) -> int:
        return (len(self.keyframes) - 1) * (self.frames_between + 1) + 1

    @property
    def keyframe_indices(self) -> dict[str, int]:
        return {k["key"]: j * (self.frames_between + 1) for j, k in enumerate(self.keyframes)}

    def frame_obstacle_tables(self, k: int) -> list[dict]:
        """The obstacle tables of frame k (0-based): keyframe tables, or smoothstep blends."""
        if not 0 <= k < self.n_frames:
            raise InputError(f"{self.source}: frame {k}: expected 0..{self.n_frames - 1}")
        span = self.frames_between + 1
        j, offset = divmod(k, span)
        if offset == 0:
            return copy.deepcopy(self.keyframes[j]["obstacles"])
        t = offset / span
        s = t * t * (3.0 - 2.0 * t)
        return [
            _blend(a, b, s)
            for a, b in zip(self.keyframes[j]["obstacles"], self.keyframes[j + 1]["obstacles"], strict=True)
        ]

    def frame_spec(self, k: int) -> SynthSpec:
        tables = self.frame_obstacle_tables(k)
        key = next((key for key, index in self.keyframe_indices.items() if index == k), None)
        obstacles = _parse_obstacles(tables, f"frame {k}", self.source, self.base.workcell_min, self.base.workcell_max)
        intent = next((kf["intent"] for kf in self.keyframes if kf["key"] == key), {}) if key else {}
        return replace(
            self.base,
            name=f"{self.name}-{k:04d}",
            obstacles=obstacles,
            frame=k,
            intent=intent,
            description=f"{self.name} frame {k}" + (f" (keyframe {key})" if key else ""),
            raw_obstacles=tuple(tables),
        )


def _blend(a, b, s: float) -> Any:
    """Interpolate two obstacle tables of the same shape: numbers linearly, others must agree."""
    if isinstance(a, bool) or isinstance(b, bool):
        return a
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return (1.0 - s) * a + s * b
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [_blend(x, y, s) for x, y in zip(a, b, strict=True)]
    if isinstance(a, dict) and isinstance(b, dict):
        return {key: _blend(a[key], b[key], s) if key in b else a[key] for key in a}
    return a


def _parse_obstacles(tables, where: str, origin: str, lo: np.ndarray, hi: np.ndarray) -> tuple:
    if not isinstance(tables, list):
        raise InputError(f"{origin}: {where}: field 'obstacles': expected a list of tables")
    obstacles, names = [], set()
    for i, table in enumerate(tables):
        label = f"{where}.obstacles[{i}]" if where else f"obstacles[{i}]"
        name, parts = obstacle_primitives(table, label, origin)
        if name in names:
            raise InputError(f"{origin}: {label}: duplicate obstacle name '{name}'")
        names.add(name)
        low = np.min([primitive_bounds(p)[0] for p in parts], axis=0)
        high = np.max([primitive_bounds(p)[1] for p in parts], axis=0)
        if np.any(high < lo) or np.any(low > hi):
            raise InputError(
                f"{origin}: {label} '{name}': lies entirely outside the workcell "
                f"{lo.tolist()}..{hi.tolist()} (its bounds {np.round(low, 3).tolist()}..{np.round(high, 3).tolist()})"
            )
        obstacles.append((name, tuple(parts)))
    return tuple(obstacles)


_COMMON_KEYS = ("target", "workcell", "voxel_size", "sensors", "noise", "fusion", "robot")


def _parse_common(top: Fields, origin: str, name: str, kind: str, description: str, seed: int) -> SynthSpec:
    target = top.vector("target", list(DEFAULT_TARGET))
    lo, hi = read_workcell(top, origin, target, DEFAULT_WORKCELL_MIN, DEFAULT_WORKCELL_MAX)
    voxel_size = top.number("voxel_size", 0.01, positive=True)

    sensors = []
    entries = top.get("sensors", None)
    if entries is None:
        sensors = list(corner_sensors(target))
    else:
        entries = top.table_list("sensors")
        if not entries:
            raise top.fail("sensors", "at least one sensor")
        for i, entry in enumerate(entries):
            f = Fields(entry, f"sensors[{i}]", origin)
            sensor_name = f.string("name")
            if "pose" in entry:
                pose = f.transform("pose")
            else:
                eye, aim = f.vector("eye"), f.vector("look_at")
                if np.linalg.norm(aim - eye) < 1e-6:
                    raise f.fail("look_at", "a point different from 'eye'", aim.tolist())
                pose = look_at(eye, aim)
            width, height = f.integer("width", 512, 1, 4096), f.integer("height", 424, 1, 4096)
            sensors.append(
                Sensor(
                    name=sensor_name,
                    transform_sensor_to_world=pose,
                    width=width,
                    height=height,
                    fx=f.number("fx", 365.0, positive=True),
                    fy=f.number("fy", 365.0, positive=True),
                    cx=f.number("cx", (width - 1) / 2),
                    cy=f.number("cy", (height - 1) / 2),
                    min_range=f.number("min_range", 0.5),
                    max_range=f.number("max_range", 4.5, positive=True),
                )
            )
            f.finish()
        names = [s.name for s in sensors]
        if len(set(names)) != len(names):
            raise top.fail("sensors", "unique sensor names", names)

    nf = Fields(top.get("noise", {}), "noise", origin)
    noise = KinectNoise(
        enabled=nf.boolean("enabled", True),
        lateral_px=nf.number("lateral_px", 1.6),
        grazing_deg=nf.number("grazing_deg", 80.0, positive=True),
        flying_pixels=nf.boolean("flying_pixels", True),
        flying_probability=nf.number("flying_probability", 0.5),
        flying_jump_m=nf.number("flying_jump_m", 0.03, positive=True),
        quantization_m=nf.number("quantization_m", 0.001),
    )
    nf.finish()
    if (
        noise.lateral_px < 0
        or not 0 <= noise.flying_probability <= 1
        or noise.quantization_m < 0
        or noise.grazing_deg > 90
    ):
        raise InputError(
            f"{origin}: field 'noise': expected lateral_px ≥ 0, flying_probability in [0, 1], "
            f"quantization_m ≥ 0, grazing_deg ≤ 90"
        )
    ff = Fields(top.get("fusion", {}), "fusion", origin)
    downsample = ff.number("downsample", voxel_size)
    fusion = FusionSettings(
        downsample=downsample,
        outlier_min_neighbours=ff.integer("outlier_min_neighbours", 3, 0, 26),
        self_filter_padding=ff.number("self_filter_padding", 0.03),
        carve_margin=ff.number("carve_margin", 0.03),
    )
    ff.finish()
    if downsample < 0 or fusion.self_filter_padding < 0 or fusion.carve_margin < 0:
        raise InputError(f"{origin}: field 'fusion': expected downsample, self_filter_padding and carve_margin ≥ 0")
    rf = Fields(top.get("robot", {}), "robot", origin)
    robot = RobotSettings(visible=rf.boolean("visible", True), park_height=rf.number("park_height", 0.8, positive=True))
    rf.finish()
    return SynthSpec(
        name=name,
        kind=kind,
        description=description,
        seed=seed,
        target=target,
        workcell_min=lo,
        workcell_max=hi,
        voxel_size=voxel_size,
        sensors=tuple(sensors),
        noise=noise,
        fusion=fusion,
        robot=robot,
        mount=default_mount(),
        occlude=(),
        intent={},
        obstacles=(),
        source=origin,
    )


def _parse_intent(value, where: str, origin: str) -> dict:
    f = Fields(value, where, origin)
    intent = {}
    for key in ("occluded", "free"):
        views = f.get(key, [])
        if not isinstance(views, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in views
        ):
            raise f.fail(key, "a list of 1-based view indices", views)
        intent[key] = list(views)
    for key in ("min_occluded", "max_occluded", "components"):
        if key in f.table:
            intent[key] = f.integer(key, low=0, high=100000)
    intent["symmetric"] = f.boolean("symmetric", False)
    text = f.get("text", None)
    if text is not None:
        intent["text"] = f.string("text")
    f.finish()
    return intent


def _header(spec: dict, origin: str, schema: str) -> tuple[Fields, str, str, int]:
    top = Fields(spec, "", origin)
    found = top.string("schema")
    if found != schema:
        raise top.fail("schema", f"'{schema}'", found)
    name = top.string("name")
    if not all(c.isalnum() or c in "_-." for c in name):
        raise top.fail("name", "letters, digits, '_', '-' or '.'", name)
    description = top.string("description")
    seed = top.integer("seed", low=0, high=2**32 - 1)
    return top, name, description, seed


def parse_synth_spec(spec: dict, origin: str = "<spec>") -> SynthSpec:
    """Validate a ``dnbv-synth/1`` dict (InputError naming ``origin`` and the field)."""
    top, name, description, seed = _header(spec, origin, SYNTH_SCHEMA)
    kind = top.string("kind")
    if kind not in ("captured", "simulated"):
        raise top.fail("kind", "'captured' or 'simulated'", kind)
    base = _parse_common(top, origin, name, kind, description, seed)
    occlude = top.table_list("occlude", [])
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in occlude):
        raise top.fail("occlude", "a list of 1-based view indices", occlude)
    if kind == "simulated" and not occlude:
        raise top.fail("occlude", "a non-empty list of views for a 'simulated' scene")
    intent = _parse_intent(top.get("intent", {}), "intent", origin)
    tables = top.table_list("obstacles", [])
    top.finish()
    obstacles = _parse_obstacles(tables, "", origin, base.workcell_min, base.workcell_max)
    return replace(base, occlude=tuple(occlude), intent=intent, obstacles=obstacles, raw_obstacles=tuple(tables))


def parse_sequence_spec(spec: dict, origin: str = "<spec>") -> SequenceSpec:
    """Validate a ``dnbv-synth-sequence/1`` dict."""
    top, name, description, seed = _header(spec, origin, SEQUENCE_SPEC_SCHEMA)
    base = _parse_common(top, origin, name, "sequence", description, seed)
    rate = top.number("rate_hz", 30.0, positive=True)
    between = top.integer("frames_between", 14, 10, 10000)
    starts = top.table_list("paper_starts", [11, 3, 22])
    roles = top.table_list("start_roles", ["free", "occluded", "free"])
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in starts):
        raise top.fail("paper_starts", "a list of 1-based view indices", starts)
    if len(roles) != len(starts) or not all(r in ("free", "occluded") for r in roles):
        raise top.fail("start_roles", f"{len(starts)} entries, each 'free' or 'occluded'", roles)
    entries = top.table_list("keyframes")
    top.finish()
    if len(entries) < 2:
        raise InputError(f"{origin}: field 'keyframes': expected at least 2 keyframes, got {len(entries)}")
    keyframes, signature = [], None
    for j, entry in enumerate(entries):
        f = Fields(entry, f"keyframes[{j}]", origin)
        key = f.string("key")
        if key in [k["key"] for k in keyframes]:
            raise f.fail("key", "a key not used by an earlier keyframe", key)
        kf = {
            "key": key,
            "description": f.string("description"),
            "intent": _parse_intent(f.get("intent", {}), f"keyframes[{j}].intent", origin),
            "obstacles": f.table_list("obstacles"),
        }
        f.finish()
        parsed = _parse_obstacles(kf["obstacles"], f"keyframes[{j}]", origin, base.workcell_min, base.workcell_max)
        names = [(t.get("name"), t.get("kind")) for t in kf["obstacles"]]
        if signature is None:
            signature = names
        elif names != signature:
            raise InputError(
                f"{origin}: keyframes[{j}] '{key}': expected the obstacles (name, kind) {signature} "
                f"of the first keyframe, in that order, got {names}"
            )
        for (oname, _), a, b in zip(
            names, kf["obstacles"], keyframes[-1]["obstacles"] if keyframes else kf["obstacles"], strict=True
        ):
            if _shape(a) != _shape(b):
                raise InputError(
                    f"{origin}: keyframes[{j}] '{key}': obstacle '{oname}' has different fields or "
                    f"list lengths than in the previous keyframe (cannot interpolate)"
                )
        del parsed
        keyframes.append(kf)
    return SequenceSpec(
        name=name,
        description=description,
        base=base,
        rate_hz=rate,
        frames_between=between,
        paper_starts=tuple(starts),
        start_roles=tuple(roles),
        keyframes=tuple(keyframes),
        source=origin,
    )


def _shape(value):
    if isinstance(value, dict):
        return tuple(sorted((k, _shape(v)) for k, v in value.items()))
    if isinstance(value, list):
        return ("list", tuple(_shape(v) for v in value))
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return "number"
    return ("value", value)


def read_synth_spec(path) -> SynthSpec | SequenceSpec:
    """Read a simulator spec file (TOML/JSON): a scene or a sequence, by its ``schema``."""
    path = Path(path)
    spec = read_spec_file(path)
    schema = spec.get("schema") if isinstance(spec, dict) else None
    if schema == SEQUENCE_SPEC_SCHEMA:
        return parse_sequence_spec(spec, str(path))
    return parse_synth_spec(spec, str(path))


def spec_digest(path) -> str:
    """sha256 of a spec file's bytes (the generated data records it, to notice a changed spec)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@lru_cache(maxsize=1)
def generator_id() -> str:
    """Identifies this simulator's code: a change to the code of planner/synth.py (not to its
    comments or docstrings) invalidates built data. sha256 of the module's AST, docstrings removed."""
    import ast

    tree = ast.parse(Path(__file__).read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            first = body[0].value
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                body[:] = body[1:] or [ast.Pass()]  # in place: body is node.body
    return "planner.io.synth.kinect_simulator@" + hashlib.sha256(ast.dump(tree).encode()).hexdigest()[:16]


# ---------------------------------------------------------------- simulate


@dataclass(frozen=True)
class SynthCapture:
    """A simulated capture: the scene (per-sensor fused clouds), the raw depth frames, and counts."""

    scene: Scene
    depth: tuple[DepthFrame, ...]
    stats: dict


def simulate(spec: SynthSpec) -> SynthCapture:
    """Ray cast every sensor of ``spec`` with the Kinect V2 model and fuse (module docstring).

    Raises InputError naming the sensor if one sees nothing inside the workcell.
    """
    workcell = [primitive for _, primitive in workcell_primitives(spec.target)]
    meshes = [primitive_mesh(p) for p in workcell]
    names = [name for name, _ in workcell_primitives(spec.target)]
    for name, parts in spec.obstacles:
        for part in parts:
            meshes.append(primitive_mesh(part))
            names.append(f"obstacle:{name}")
    robot_caster = None
    if spec.robot.visible:
        arm = robot_meshes(spec.mount, spec.target, spec.robot.park_height)
        meshes += arm
        names += ["robot"] * len(arm)
        robot_caster = _robot_raycaster(arm)
    caster = make_raycaster(meshes)
    frames, raw = [], []
    for k, sensor in enumerate(spec.sensors):
        rng = np.random.default_rng([spec.seed, spec.frame, k])
        frame = render_depth(caster, sensor, spec.noise, rng)
        frames.append(frame)
        raw.append((sensor, back_project(frame.depth, sensor)))
    kept, stats = fuse(
        raw, spec.workcell_min, spec.workcell_max, spec.voxel_size, spec.fusion, robot_caster, [f.depth for f in frames]
    )
    for (sensor, _), points in zip(raw, kept, strict=True):
        if len(points) == 0:
            raise InputError(
                f"{spec.source}: sensor '{sensor.name}' sees nothing inside the workcell "
                f"{spec.workcell_min.tolist()}..{spec.workcell_max.tolist()} (check its pose)"
            )
    stats["flying_pixels"] = int(sum(f.flying.sum() for f in frames))
    stats["geometry_names"] = names
    clouds = tuple(
        Cloud(points, sensor.name, f"synth:{spec.name}:{sensor.name}")
        for (sensor, _), points in zip(raw, kept, strict=True)
    )
    notes = {
        "made_by": generator_id(),
        "kind": spec.kind,
        "description": spec.description,
        "seed": spec.seed,
        "frame": spec.frame,
        "intent": spec.intent,
        "obstacles": [name for name, _ in spec.obstacles],
    }
    if spec.robot.visible:  # where the arm the sensors saw was: the live planner's self-filter
        notes["arm_joints"] = [float(x) for x in parked_joints(spec.mount, spec.target, spec.robot.park_height)]
    scene = Scene(
        name=spec.name,
        target_in_world=np.array(spec.target),
        table_normal=np.array([0.0, 0.0, 1.0]),
        dome=DomeSettings(),
        projection=ProjectionSettings(),
        workcell_min=np.array(spec.workcell_min),
        workcell_max=np.array(spec.workcell_max),
        voxel_size=spec.voxel_size,
        sensors=spec.sensors,
        clouds=clouds,
        mount=spec.mount,
        forced_occlusions=spec.occlude,
        source=spec.source,
        notes=notes,
    )
    return SynthCapture(scene, tuple(frames), stats)
