"""The simulated workcell's layout: the target, the workcell box, the floor and the corner posts the
four sensors hang from (paper sec. 7.1), and the sensors' poses."""

from __future__ import annotations

import numpy as np

from planner.cell.scene_spec import Sensor

DEFAULT_TARGET = (0.25, 0.05, 0.03)


DEFAULT_WORKCELL_MIN = (-0.95, -0.75, -0.02)


DEFAULT_WORKCELL_MAX = (0.95, 0.75, 1.0)


FLOOR_Z = -0.75


POST_XY = (1.0, 0.8)  # the structure's corner posts; the sensors hang just inside them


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
