"""The occupied space around the dome: where tracking looks for occluders before they enter it,
and for the people the arm must not sweep through outside it (issue 11).

The projective labeller (`planner.projective`) labels only the dome's cone: the voxels that can
occlude a view. A hand reaching in is invisible to it until it crosses the hemisphere, so a
predictor fed the cone alone can only react. `WatchRegion` widens the view: every ``stride``-th
pixel of each sensor's depth image, back-projected, kept inside a ball of the dome's radius plus
``pad`` about the target and above the table top, and outside the hemisphere (the cone's own
SEEN voxels cover that), snapped to the cell's voxel lattice. These are surface voxels, unfused:
enough to track an occluder's motion and to keep the arm off it, not a free-space map.

Assumptions: the table top (`RobotMount.table_top_z`) is the only static surface in the region
(the target is inside the predictor's and the sweep's target clearance); the robot itself is not
in the sensors' data (true of the simulated cells; a real cell must drop the arm's own points,
e.g. within its link capsules at the measured joints, before this); a stride of 3 at 1 m from a
Kinect V2 (≈ 2.7 mm per pixel) still puts a point in every 1 cm surface voxel facing the sensor.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from planner.projection import ProjectionSettings, projection_origin
from planner.projective import _pixel_rays
from planner.voxels import first_of_each_cell

WATCH_PAD_M = 0.35  # beyond the dome: a hand at 1.5 m/s covers it in ≈ 0.23 s
WATCH_STRIDE = 3  # pixels
TABLE_CLEARANCE_M = 0.015  # points this close above the table top are the table


@dataclass(frozen=True, eq=False)
class WatchRegion:
    """centre: (3,) world m, the target; radius: m, the dome's plus the pad; floor_z: m, points
    at or below are the table; origin, normal, dome_radius: the hemisphere left to the cone
    (its projection origin (3,), axis (3,), radius m); lattice_origin (3,), voxel_size m: the
    cell grid's lattice; rays: sensor name → (pixel index (P,) into the flattened image, rays
    (P, 3) world, sensor position (3,) world)."""

    centre: np.ndarray
    radius: float
    floor_z: float
    origin: np.ndarray
    normal: np.ndarray
    dome_radius: float
    lattice_origin: np.ndarray
    voxel_size: float
    rays: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]]

    @classmethod
    def build(
        cls,
        dome,
        grid,
        projection: ProjectionSettings,
        sensors,
        table_top_z: float,
        pad: float = WATCH_PAD_M,
        stride: int = WATCH_STRIDE,
    ) -> WatchRegion:
        rays = {}
        for sensor in sensors:
            v, u = np.mgrid[0 : sensor.height : stride, 0 : sensor.width : stride]
            pixels = (v * sensor.width + u).reshape(-1)
            position = np.asarray(sensor.transform_sensor_to_world, dtype=np.float64)[:3, 3]
            rays[sensor.name] = (pixels, _pixel_rays(sensor)[pixels], position)
        return cls(
            np.asarray(dome.target_in_world, dtype=np.float64),
            float(dome.radius + pad),
            float(table_top_z + TABLE_CLEARANCE_M),
            projection_origin(dome, projection),
            np.asarray(dome.normal_in_world, dtype=np.float64),
            float(dome.radius),
            np.asarray(grid.origin, dtype=np.float64),
            float(grid.voxel_size),
            rays,
        )

    def voxels(self, depths: Mapping[str, np.ndarray]) -> np.ndarray:
        """(M, 3) world m: the centres of the lattice voxels holding a depth point (depth images
        (H, W) float m, 0 = no return, per sensor) inside the region and outside the hemisphere."""
        chunks = []
        for name, (pixels, rays, position) in self.rays.items():
            depth = depths.get(name)
            if depth is None:
                continue
            d = np.asarray(depth, dtype=np.float64).reshape(-1)[pixels]
            ok = d > 0
            points = position + rays[ok] * d[ok, None]
            chunks.append(points)
        if not chunks:
            return np.zeros((0, 3))
        points = np.concatenate(chunks)
        to_centre = points - self.centre
        offset = points - self.origin
        keep = (
            (np.einsum("ij,ij->i", to_centre, to_centre) <= self.radius**2)
            & (points[:, 2] > self.floor_z)
            & ~((offset @ self.normal > 0) & (np.einsum("ij,ij->i", offset, offset) <= self.dome_radius**2))
        )
        cells = np.floor((points[keep] - self.lattice_origin) / self.voxel_size).astype(np.int64)
        return self.lattice_origin + (cells[first_of_each_cell(cells)] + 0.5) * self.voxel_size
