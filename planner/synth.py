"""Simulated depth captures of a workcell (paper sec. 7.1: four Kinect V2 around a table).

This module ray casts simple meshes (table, target, capsule arms) with Open3D's
``RaycastingScene`` from pinhole sensors and returns the points each sensor measured, in the
world frame. It is the capture side of the built-in demo scene; the dataset issue extends it with
the Kinect V2 noise model and the eight scenes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.robot import default_mount
from planner.scene import Cloud, DomeSettings, Scene, Sensor
from planner.projection import ProjectionSettings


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


def capsule_mesh(capsule: Capsule):
    import open3d as o3d

    start, end = np.asarray(capsule.start, float), np.asarray(capsule.end, float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=capsule.radius, height=max(length, 1e-6), resolution=24)
    # Cylinder is along +z centred at the origin: rotate +z onto the axis, move to the midpoint.
    from planner.dome import rotation_z_to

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


def capture(meshes, sensor: Sensor) -> np.ndarray:
    """(N, 3) world points where the sensor's pixel rays hit ``meshes`` within its range."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    transform_world_to_sensor = np.linalg.inv(sensor.transform_sensor_to_world)
    rays = scene.create_rays_pinhole(
        o3d.core.Tensor(sensor.intrinsic_matrix()), o3d.core.Tensor(transform_world_to_sensor),
        sensor.width, sensor.height,
    )
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy().reshape(-1)
    rays_np = rays.numpy().reshape(-1, 6)
    hits = np.isfinite(t)
    points = rays_np[hits, :3] + t[hits, None] * rays_np[hits, 3:]
    depth = (points - sensor.origin_in_world) @ sensor.transform_sensor_to_world[:3, 2]
    return points[(depth >= sensor.min_range) & (depth <= sensor.max_range)]


def corner_sensors(target_in_world, half_x: float = 0.95, half_y: float = 0.75, height: float = 1.3,
                   stride: int = 1) -> tuple[Sensor, ...]:
    """Four Kinect V2-like sensors (512 × 424 px, fx = fy = 365 px) on the workcell's corners,
    looking at the target. ``stride`` > 1 keeps every stride-th pixel (fewer points)."""
    target = np.asarray(target_in_world, float)
    sensors = []
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)], start=1):
        eye = np.array([sx * half_x, sy * half_y, height])  # the structure's corners, table-centred
        w, h = 512 // stride, 424 // stride
        sensors.append(Sensor(name=f"kinect_{k}", transform_sensor_to_world=look_at(eye, target),
                              width=w, height=h, fx=365.0 / stride, fy=365.0 / stride,
                              cx=(w - 1) / 2, cy=(h - 1) / 2))
    return tuple(sensors)


def demo_scene(stride: int = 1) -> Scene:
    """The built-in demo: a table (top at z = 0), a small target box, one arm reaching over the
    top of the target from the −x side, seen by four corner sensors. Built in code, no files.

    The target is 0.25 m off the robot base's axis (the UR10 hangs over the table centre): right
    below the base every view tilted less than ≈12° is out of reach (the wrist offset d4), while
    here three views are, as in the paper (sec. 7.3)."""
    target = np.array([0.25, 0.05, 0.03])
    table = Box((-0.8, -0.6, -0.05), (0.8, 0.6, 0.0))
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
        name="demo", target_in_world=target, table_normal=np.array([0.0, 0.0, 1.0]), dome=DomeSettings(),
        projection=ProjectionSettings(), workcell_min=workcell_min, workcell_max=workcell_max, voxel_size=0.01,
        sensors=sensors, clouds=tuple(clouds), mount=default_mount(),
        notes={"made_by": "planner.synth.demo_scene", "occlusion": "one arm over the top of the target from -x"},
    )
