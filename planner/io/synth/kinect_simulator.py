"""Simulated Kinect V2 captures of a workcell (paper sec. 7.1: four Kinect V2 around a table).

Meshes (table, structure, target, UR10, people's arms, heads and shoulders, tools) are ray cast
with Open3D's ``RaycastingScene`` from pinhole depth sensors. `demo_scene` (the built-in demo)
uses the noise-free `capture`; the datasets use `simulate`, which adds the Kinect V2 noise model
and fuses the four sensors as the paper does with OctoMap (sec. 7).

Kinect V2 model (`KinectNoise`, `ray_cast_depth`, per-pixel numba kernel; Fankhauser et al. 2015, "Kinect v2 for mobile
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
                  tests (`planner.io.dataset_build.check_intent`), reported by `dnbv datasets list`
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

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.cell.pinhole_camera import back_project
from planner.cell.robot_mount import default_mount
from planner.cell.scene_spec import Cloud, DomeSettings, Scene
from planner.core.occluder_projection import ProjectionSettings
from planner.io.synth.kinect_model import DepthFrame, ray_cast_depth
from planner.io.synth.parked_robot import parked_joints, robot_meshes, robot_raycaster
from planner.io.synth.primitives import Box, Capsule, box_mesh, capsule_mesh, capture, make_raycaster, primitive_mesh
from planner.io.synth.synth_spec import SynthSpec
from planner.io.synth.workcell import DEFAULT_TARGET, FLOOR_Z, POST_XY, corner_sensors
from planner.perception.fusion import fuse

TABLE_MIN, TABLE_MAX = (-0.8, -0.6, -0.05), (0.8, 0.6, 0.0)


# ---------------------------------------------------------------- primitives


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


#: Modules of `planner.io.synth` only the recorded people use (the mocap benchmark's cache id
#: covers them, `planner.io.mocap_benchmark.code_id`): a change to them rebuilds no dataset.
RECORDED_PEOPLE_MODULES = ("recorded_people.py", "capsule_caster.py")


@lru_cache(maxsize=1)
def generator_id() -> str:
    """Identifies the simulator's code: a change to the code of `planner.io.synth` (but
    `RECORDED_PEOPLE_MODULES`), of the camera model it renders and back-projects with
    (`planner.cell.pinhole_camera`) or of the fusion it applies (`planner.perception.fusion`),
    not to comments or docstrings, invalidates built data. sha256 over those modules' ASTs,
    docstrings removed, in a fixed order."""
    synth = Path(__file__).resolve().parent
    planner = synth.parents[1]
    camera, fusion = planner / "cell" / "pinhole_camera.py", planner / "perception" / "fusion.py"
    modules = [path for path in sorted(synth.glob("*.py")) if path.name not in RECORDED_PEOPLE_MODULES]
    return "planner.io.synth@" + code_digest([*modules, camera, fusion])


def code_digest(paths) -> str:
    """16 hex digits of sha256 over the ASTs of the Python files ``paths``, in that order, their
    docstrings removed (a change of comments or docstrings does not change it)."""
    import ast

    digest = hashlib.sha256()
    for path in paths:
        path = Path(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
                first = body[0].value
                if isinstance(first, ast.Constant) and isinstance(first.value, str):
                    body[:] = body[1:] or [ast.Pass()]  # in place: body is node.body
        digest.update(path.name.encode() + ast.dump(tree).encode())
    return digest.hexdigest()[:16]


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
        robot_caster = robot_raycaster(arm)
    caster = make_raycaster(meshes)
    frames, raw = [], []
    for k, sensor in enumerate(spec.sensors):
        rng = np.random.default_rng([spec.seed, spec.frame, k])
        frame = ray_cast_depth(caster, sensor, spec.noise, rng)
        frames.append(frame)
        raw.append((sensor, back_project(sensor, frame.depth)))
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
    return SynthCapture(spec_scene(spec, clouds, notes), tuple(frames), stats)


def spec_scene(spec: SynthSpec, clouds: tuple = (), notes: dict | None = None) -> Scene:
    """The `Scene` of a spec's workcell (target, workcell box, sensors, mount, forced
    occlusions) with ``clouds`` and ``notes``: what `simulate` returns, and the cell a live
    planner is built from."""
    return Scene(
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
        notes={} if notes is None else notes,
    )
