"""The fast path of rendering a recorded-people frame (`FastRenderer`) and the cell it is in.

Each frame is ray cast with the datasets' Kinect V2 model, sensors and parked UR10: the fixed
workcell and the UR10 are one Open3D scene built once, the people exact capsules ray cast in
closed form (`planner.io.synth.capsule_caster`) beside it. The live planner reads a fixed set of
pixels of each sensor — the cone voxels' pixels, the pixels whose ray crosses the dome, the
watch region's and the sweep region's (`read_pixels`) — and only those, dilated by one pixel for
the Kinect model's 3 × 3 neighbourhood, are cast (`ray_cast_depth` with ``pixels``: every random
stream is drawn for the whole image, so a read pixel's depth equals the whole image's to the
bit; the sweep region's every 3rd pixel makes that nearly the whole image here)."""

from __future__ import annotations

import numpy as np

from planner.io.synth import recorded_people as rp
from planner.io.synth.capsule_caster import CapsuleScene
from planner.io.synth.kinect_model import pixel_subset, ray_cast_depth
from planner.io.synth.kinect_simulator import spec_scene, workcell_primitives
from planner.io.synth.parked_robot import parked_joints, robot_meshes
from planner.io.synth.primitives import make_raycaster, primitive_bounds, primitive_mesh
from planner.io.synth.synth_spec import SEQUENCE_SPEC_SCHEMA, parse_sequence_spec
from planner.perception.live_planner import LivePlanner, SensorFrame

SEED = 7000  # the noise streams' seed: frame k of sensor i draws from [SEED, k, i]


def base_spec(name: str = "mocap"):
    """The datasets' workcell as a `planner.io.synth.synth_spec.SynthSpec` (four corner Kinect
    V2 aimed at the target, the default noise, the parked UR10), no obstacles, its target the
    people's workpiece (`planner.io.synth.recorded_people.MOCAP_TARGET`)."""

    keyframe = {"description": "the workcell", "obstacles": []}
    spec = {
        "schema": SEQUENCE_SPEC_SCHEMA,
        "name": name,
        "description": "recorded people",
        "seed": SEED,
        "target": list(rp.MOCAP_TARGET),
        "keyframes": [{"key": "a", **keyframe}, {"key": "b", **keyframe}],
    }
    return parse_sequence_spec(spec, f"<mocap benchmark {name}>").base


def read_pixels(planner) -> dict[str, np.ndarray]:
    """Sensor name → (H, W) bool: the pixels the live planner reads (module docstring)."""
    cell = planner.cell
    out = {}
    for sensor in cell.scene.sensors:
        mask = np.zeros(sensor.height * sensor.width, dtype=bool)
        lookup = cell.cone.sensors.get(sensor.name)
        if lookup is not None:
            mask[lookup.voxel_pixel] = True
            mask[lookup.ray_pixel] = True
        for region in (cell.watch, cell.sweep_region):
            if sensor.name in region.sensors:
                mask[region.sensors[sensor.name].pixel] = True
        out[sensor.name] = mask.reshape(sensor.height, sensor.width)
    return out


class FastRenderer:
    """The fixed part of rendering a frame, built once: the cell's scene and live planner, the
    fixed workcell + parked UR10 ray-casting scene, the pixels read, the UR10's joints."""

    def __init__(self):

        self.spec = base_spec()
        spec = self.spec
        meshes = [primitive_mesh(p) for _, p in workcell_primitives(spec.target)]
        meshes += robot_meshes(spec.mount, spec.target, spec.robot.park_height)
        self.fixed = make_raycaster(meshes)
        self.arm_joints = np.asarray(parked_joints(spec.mount, spec.target, spec.robot.park_height), dtype=np.float64)
        self.scene = spec_scene(spec)
        self.planner = LivePlanner(self.scene)
        self.pixels = read_pixels(self.planner)
        self.subsets = {name: pixel_subset(mask) for name, mask in self.pixels.items()}

    def depths(self, people, frame: int, pixels: bool = True, meshes: bool = False) -> dict[str, np.ndarray]:
        """Sensor name → (H, W) uint16 mm of frame ``frame`` with ``people`` (a list of primitive
        lists, one per person), only the read pixels (``pixels``) or the whole image. The people
        are exact capsules (`planner.io.synth.capsule_caster`), or with ``meshes`` the datasets'
        meshes of them (`planner.io.synth.primitives.primitive_mesh`; that scene asked only for
        the rays within a person's bounding box)."""

        bounds = None
        if meshes:
            moving = make_raycaster([primitive_mesh(p) for parts in people for p in parts])
            boxes = []
            for parts in people:
                ends = np.array([primitive_bounds(p) for p in parts])  # (P, 2, 3)
                boxes.append((ends[:, 0].min(axis=0), ends[:, 1].max(axis=0)))
            bounds = [None, boxes]
        else:
            moving = CapsuleScene.of_primitives([p for parts in people for p in parts])
        out = {}
        for k, sensor in enumerate(self.spec.sensors):
            rng = np.random.default_rng([self.spec.seed, int(frame), k])
            subset = self.subsets[sensor.name] if pixels else None
            casters = [self.fixed, moving]
            out[sensor.name] = ray_cast_depth(casters, sensor, self.spec.noise, rng, subset, bounds).depth_mm()
        return out

    def occupancy(self, depths: dict[str, np.ndarray], stamp: float):

        return self.planner.occupancy(SensorFrame(stamp, depths, arm_joints=self.arm_joints))


_RENDERER: list[FastRenderer] = []


def renderer() -> FastRenderer:
    """The process's `FastRenderer` (built on first use)."""
    if not _RENDERER:
        _RENDERER.append(FastRenderer())
    return _RENDERER[0]
