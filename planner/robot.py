"""UR10 arm for the dome views: model, mount, one IK configuration per view, σ_jt (paper sec. 5.4).

The paper's state carries the arm's joint parameters j_t (sec. 5) and scores a move by the
joint-space step between the current and the next view, P_jt ∝ exp(-½ Δjᵀ Σ⁻¹ Δj) with
Σ = σ_jt² I, σ_jt² being "the variance of the distances in joint space between all camera
positions" (eq. 12). That needs one joint configuration per dome view. This module builds the
UR10 of example-robot-data with Pinocchio, mounts it top-down above the table (sec. 7.1), solves
one configuration per view with a damped-least-squares (DLS) IK on the 5-DOF "look at" task, and
classifies each view as reachable or not (joint limits, self-collision, table collision).

Frames (all transforms are 4×4 homogeneous, metres):

* ``world``: the scene frame. The table top is the plane through ``RobotMount.table_centre``
  with unit normal ``RobotMount.table_normal`` (z = 0, normal +z in the shipped scenes; a scene
  spec gives them as ``table_centre`` and ``table_normal``, so a scene written in any frame, e.g.
  a sensor's own, puts the table where its dome, target and mount are).
* ``table``: the table box's frame: origin at ``table_centre``, +z = ``table_normal``, x and y
  the dome frame's (`planner.dome.rotation_z_to` of the normal: world x, y when the normal is +z).
* ``base_link``: the URDF root. ``RobotMount.transform_base_to_world`` maps base_link
  coordinates to world. The model itself stays in base_link coordinates; world quantities are
  mapped into base_link once per call (the look-at task is invariant to a rigid change of frame).
* ``base``: the UR controller base, base_link rotated by π about z. ur-analytic-ik works in it.
* ``tool0``: the flange. ``camera``: ``tool0 ← camera`` is ``RobotMount.transform_camera_to_tool``;
  the optical axis is the camera frame's +z.

Method notes
------------
* **Mount (sec. 7.1, "top-mounted above the center of the table").** Default base_link origin
  1.4 m above the table top, z axis pointing down (rotation R_x(π)), above the table centre.
  **The arm's obstacle is the table plane of the scene, not world z = 0:** a box of half extents
  ``table_half_extents_xy`` (default 0.8 × 0.6 m) along the table frame's x, y, 5 cm thick below
  the plane, its top face centred at ``table_centre`` (default (0, 0, 0), under the default
  base), its top face's normal ``table_normal`` (default +z). The box is placed in base_link
  coordinates, so a rigid change of the whole scene's frame (mount, target, dome, table) leaves
  every collision check, and so every reachable view, as it was. Fully stretched straight down
  the flange stops 9 cm above the default table, so with the default mount the table is a
  constraint only in principle. The ceiling/mounting structure and the camera body are not
  modelled (no geometry given); only the 1 cm ee_link box of the URDF sits at the flange.
* **Task.** 5 DOF: camera origin at the view position, optical axis (camera +z) through the
  target; the roll about the axis is free (the dome fixes where the camera is and what it looks
  at, nothing else).
* **DLS.** Error e = [p_des − p ; θ·u] where u θ is the rotation taking the current axis z onto
  the desired one (u ∥ z × z_des; using θ rather than |z × z_des| = sin θ keeps the error
  monotonic beyond 90°). The rotation rows of the LOCAL_WORLD_ALIGNED camera-frame Jacobian are
  projected onto the plane ⊥ z, i.e. (I − z zᵀ) J_ω, and written in the camera's own x, y axes,
  so the task Jacobian is 5×6 without a structurally zero row (same step as the 6-row form).
  dq = Jᵀ(J Jᵀ + λ² I)⁻¹ e with adaptive damping λ² = ½‖e‖² + 1e-6 (Sugihara's error-dependent
  damping: strong far from the solution, nearly Gauss-Newton close to it, so it converges
  quadratically: 4-7 steps from a neighbouring view or from home), ‖dq‖ clipped to 0.5 rad.
  Converged when the position error < ``POSITION_TOLERANCE`` = 1e-6 m and the axis error
  < ``AXIS_TOLERANCE`` = 1e-6 rad, far tighter than the required 1 mm / 0.5°. At most 100
  steps; a solve stops early when e fell by < 2 % over 5 steps (a local minimum: out of reach
  from that seed). ~20-30 µs per step, ~0.2 ms per view (warm start, collision check incl.).
* **Joint limits.** From the URDF: ±2π for all joints, elbow ±π. A converged q is shifted by
  multiples of 2π per joint to the representative within the limits nearest to the seed (the
  same pose; keeps the sweep continuous, never a blind wrap to [-π, π]). Only if a joint has no
  such representative the attempt fails with "joint_limits", which cannot happen with these
  limits (every angle has a representative in a 2π-wide range), so the reasons seen are "ik"
  and "collision". The check is kept for narrower limits (e.g. ur10_joint_limited_robot.urdf).
* **Collision (coal through pinocchio.computeCollisions on the URDF collision STLs).**
  Self-collision pairs follow MoveIt's setup-assistant rule: a pair of links is *not* checked
  if they are adjacent in the chain (ee_link is fixed on wrist_3, so it counts as wrist_3), in
  contact at ``HOME_CONFIGURATION`` (none beyond the adjacent ones), or never in contact in
  20 000 configurations sampled uniformly within the limits (numpy seed 0); the 7 "never"
  pairs are base–upper_arm, base–wrist_1, shoulder–wrist_1, shoulder–wrist_2, wrist_1–wrist_3,
  wrist_1–ee, wrist_2–ee. That leaves the 14 ``SELF_COLLISION_PAIRS``
  (`derive_self_collision_pairs` re-derives them). Every moving link is checked against the
  table box (base_link is fixed). Stop at the first contact: ~25 µs per configuration (all 27
  pairs with contacts took 6 ms: the overlapping adjacent meshes dominate). Collisions are only
  checked for converged, in-limit solutions.
* **One consistent branch.** Views are visited in a nearest-neighbour (Prim) sweep: first the
  view highest above the target (smallest angle to the mount's table normal), seeded from the fixed
  ``HOME_CONFIGURATION`` (pan 0, upper arm horizontal, elbow up i.e. towards the mount, wrist
  pointing the camera straight down; smallest singular value of the tool Jacobian 0.17 m, far
  from the elbow, wrist and shoulder singularities) with the pan turned towards the view; then
  always the unvisited view closest (camera positions, m) to an already reachable one,
  warm-started from that view. Only a failing view is retried, in this order: the wrist flip of
  that seed (q4 ± π, -q5, q6 ± π: views reachable only with the wrist on the other side of its
  q5 = 0 singularity), the turned home, the 2nd and 3rd nearest reachable views; seeds within
  0.3 rad of a tried one are skipped. The reported failure reason is the furthest any attempt
  got (collision > joint_limits > ik), with that attempt's errors. With ``order`` the views are
  visited in that order instead, each still warm-started from the nearest reachable view so far.
  Checked against ur-analytic-ik (all 8 closed-form branches, 24 rolls, collision-checked) on
  96 target placements up to 0.4 m off the base axis: the same views are reachable. Known limit:
  a view reachable only with the arm fully stretched (elbow ≈ 0) may be reported "ik".
* **Why views are unreachable here.** The UR shoulder offset d4 = 0.164 m keeps the wrist_3
  origin (0.092 m behind the flange along the tool axis) at least d4 from the base z axis, so
  with the camera on the flange axis every view whose wrist point falls inside that cylinder is
  out of reach ("ik"). Target right below the base: all views tilted < 12° (6 of 44).
* **Demo geometry (dome r = 0.7 m, 2 subdivisions, θ ≤ 45°, 44 views; numbers are the 1-based
  spiral indices of planner/dome.py).** With the default mount, target on the table at
  (0.25, 0.05, 0) m (0.255 m off the base axis): 3 unreachable views, 8, 17, 30, all "ik", like
  the paper's 3 of 44 (its 6, 7, 8 are not reproducible exactly, the paper's numbering and
  robot placement being unknown); the wrist-cylinder margin of every view is ≥ 2.8 cm, so the
  set is robust to a ~1 cm calibration change. (0.25, 0, 0) gives 4 (8, 17, 29, 30, margin 0.5
  cm); (0.1, 0, 0) gives 3 (2, 3, 8, margin 1.9 cm).
* **Joint distance.** Per-joint difference wrapped to (-π, π] for the joints whose range is
  ±2π (such a joint reaches either representation of an angle, so the short way round is a real
  motion), not for the elbow: its range is [-π, π] and it cannot pass through ±π, so its plain
  difference is the motion. Then the Euclidean norm (rad): the flat-torus metric, symmetric and
  satisfying the triangle inequality.
* **σ_jt (eq. 12).** Population standard deviation (ddof = 0) of the joint distances over all
  pairs i < j of reachable views; NaN with fewer than two reachable views. Demo: 0.77 rad.
* **Cache.** ``solve_views`` results are kept per (mount.key(), positions, target, order) bytes
  in an explicit LRU of 32 (`clear_caches` empties it); the UR10 (~40 ms to build, meshes
  included) is kept per mount.key() (LRU of 4). Returned arrays are read-only so a cached
  result cannot be corrupted by a caller. Not thread-safe (one pinocchio.Data per robot).
"""

from __future__ import annotations

import collections
import math
import pathlib
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

# scipy.linalg.lapack star-imports its wrappers from a compiled module, which pyright cannot see into
from scipy.linalg.lapack import dposv as _dposv  # pyright: ignore[reportAttributeAccessIssue]

URDF_NAME = "ur10_robot.urdf"
TOOL_FRAME = "tool0"
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera"
#: The camera's body: a box in the camera frame (m; z along the view, so it sits behind the optical
#: centre, on the flange side). The simulated sensors see it (`planner.synth`); the swept volume
#: and the self-filter hold it (`planner.sweep`).
CAMERA_BODY_MIN_IN_CAMERA = (-0.045, -0.03, -0.06)
CAMERA_BODY_MAX_IN_CAMERA = (0.045, 0.03, 0.0)

POSITION_TOLERANCE = 1e-6  # m, DLS convergence on the camera position
AXIS_TOLERANCE = 1e-6  # rad, DLS convergence on the optical axis direction
MAX_ITERATIONS = 100
STALL_WINDOW, STALL_RATIO = 5, 0.98  # stop when the error fell < 2 % over 5 steps (a local minimum)
MAX_STEP = 0.5  # rad, clip of ‖dq‖ per DLS step (keeps far-from-solution steps in the linear regime)
DAMPING_FLOOR = 1e-6  # λ₀², keeps J Jᵀ + λ² I invertible at singularities
TABLE_THICKNESS = 0.05  # m
SEED_SPACING = 0.3  # rad, retry seeds closer than this to a tried one are skipped

#: Fixed home (rad): pan 0, upper arm horizontal, elbow up (towards the mount), wrist pointing
#: down (q2 + q3 + q4 = -3π/2, q5 = -π/2 puts tool0 +z along base_link +z, i.e. to the table).
HOME_CONFIGURATION = np.array([0.0, 0.0, -2.0, -1.5 * np.pi + 2.0, -0.5 * np.pi, 0.0])
HOME_CONFIGURATION.setflags(write=False)

#: Joints whose difference is wrapped in `joint_distance` (range ±2π); the elbow (±π) is not.
WRAPPED_JOINTS = np.array([True, True, False, True, True, True])
WRAPPED_JOINTS.setflags(write=False)

#: Self-collision pairs kept by the rule in "Method notes" (URDF link names).
SELF_COLLISION_PAIRS: tuple[tuple[str, str], ...] = (
    ("base_link", "forearm_link"),
    ("base_link", "wrist_2_link"),
    ("base_link", "wrist_3_link"),
    ("base_link", "ee_link"),
    ("shoulder_link", "forearm_link"),
    ("shoulder_link", "wrist_3_link"),
    ("shoulder_link", "ee_link"),
    ("upper_arm_link", "wrist_1_link"),
    ("upper_arm_link", "wrist_2_link"),
    ("upper_arm_link", "wrist_3_link"),
    ("upper_arm_link", "ee_link"),
    ("forearm_link", "wrist_2_link"),
    ("forearm_link", "wrist_3_link"),
    ("forearm_link", "ee_link"),
)
#: Links checked against the table (all moving links).
TABLE_COLLISION_LINKS: tuple[str, ...] = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "ee_link",
)
TABLE_GEOMETRY = "table"

_RIGID_MESSAGE = "expected a rigid 4x4 transform (orthonormal rotation, det +1, last row 0 0 0 1)"


def ur10_urdf_path() -> pathlib.Path:
    """Path of example-robot-data's ``ur10_robot.urdf`` (joint limits ±2π, elbow ±π)."""
    from example_robot_data import robots_loader

    folder = pathlib.Path(robots_loader.getModelPath(f"ur_description/urdf/{URDF_NAME}"))
    path = folder / "ur_description" / "urdf" / URDF_NAME
    if not path.is_file():
        raise FileNotFoundError(f"UR10 URDF not found at {path}")
    return path


def _package_dirs(urdf_path: pathlib.Path) -> list[str]:
    """Folders that resolve ``package://example-robot-data/...`` mesh URIs."""
    for parent in urdf_path.resolve().parents:
        if (parent / "example-robot-data").is_dir():
            return [str(parent)]
    raise FileNotFoundError(f"no 'example-robot-data' share folder above {urdf_path}")


def validate_rigid(transform, name: str, atol: float = 1e-6) -> None:
    """Raise ValueError naming ``name`` unless ``transform`` is a finite rigid (4, 4) transform.

    Rigid: rotation block orthonormal (‖RᵀR − I‖∞ ≤ atol), det R = +1 and last row 0 0 0 1,
    both within atol. The message starts with "<name>: expected a rigid 4x4 transform ...".
    """
    try:
        matrix = np.asarray(transform, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: {_RIGID_MESSAGE}; got a non-numeric value") from None
    if matrix.shape != (4, 4):
        raise ValueError(f"{name}: {_RIGID_MESSAGE}; got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name}: {_RIGID_MESSAGE}; got non-finite entries")
    rotation = matrix[:3, :3]
    if np.abs(rotation.T @ rotation - np.eye(3)).max() > atol:
        raise ValueError(f"{name}: {_RIGID_MESSAGE}; rotation is not orthonormal")
    if abs(np.linalg.det(rotation) - 1.0) > atol:
        raise ValueError(f"{name}: {_RIGID_MESSAGE}; det = {np.linalg.det(rotation):+.6f}")
    if np.abs(matrix[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > atol:
        raise ValueError(f"{name}: {_RIGID_MESSAGE}; last row = {matrix[3].tolist()}")


def _default_transform_base_to_world() -> np.ndarray:
    # Top-down mount: base_link 1.4 m above the table, its z axis pointing down (R_x(π)).
    transform = np.diag([1.0, -1.0, -1.0, 1.0])
    transform[:3, 3] = (0.0, 0.0, 1.4)
    return transform


def _float_pair(value, name: str, positive: bool) -> tuple[float, float]:
    try:
        pair = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected two numbers, got {value!r}") from None
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair) or (positive and min(pair) <= 0.0):
        kind = "two positive finite numbers (m)" if positive else "two finite numbers (m)"
        raise ValueError(f"{name}: expected {kind}, got {value!r}")
    return pair


def _read_only_vector(value, name: str, unit: bool) -> np.ndarray:
    """(3,) float64 read-only copy of ``value``; ``unit``: non-zero, scaled to length 1. Else ValueError."""
    try:
        vector = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        vector = np.zeros(0)
    length = float(np.linalg.norm(vector)) if vector.shape == (3,) else 0.0
    if vector.shape != (3,) or not np.all(np.isfinite(vector)) or (unit and not length > 1e-9):
        kind = "a non-zero finite 3-vector" if unit else "a finite 3-vector (m)"
        raise ValueError(f"{name}: expected {kind}, got {value!r}")
    if unit:
        vector = vector / length
    vector.setflags(write=False)
    return vector


@dataclass(frozen=True, eq=False)
class RobotMount:
    """Where the arm, the camera and the table are (world frame, m).

    transform_base_to_world: (4, 4) world ← base_link. Default: base 1.4 m above the table
        centre, z down (translation (0, 0, 1.4), rotation R_x(π)).
    transform_camera_to_tool: (4, 4) tool0 ← camera; optical axis = camera +z. Default identity
        (camera on the flange axis, looking out of the flange).
    table_centre: (3,) world m, the centre of the table top; the table plane passes through it.
    table_normal: (3,) world, the table plane's normal (stored scaled to unit length), pointing
        to the side the arm and the dome are on. The arm's table obstacle follows this plane (not
        world z = 0): see `transform_table_to_world`.
    table_half_extents_xy: (m) half sizes of the table box (5 cm thick, below the plane) along the
        table frame's x, y (`transform_table_to_world`).
    """

    transform_base_to_world: np.ndarray = field(default_factory=_default_transform_base_to_world)
    transform_camera_to_tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    table_centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    table_normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    table_half_extents_xy: tuple[float, float] = (0.8, 0.6)

    def __post_init__(self) -> None:
        for name in ("transform_base_to_world", "transform_camera_to_tool"):
            validate_rigid(getattr(self, name), name)
            matrix = np.array(getattr(self, name), dtype=np.float64)  # private read-only copy
            matrix.setflags(write=False)
            object.__setattr__(self, name, matrix)
        object.__setattr__(self, "table_centre", _read_only_vector(self.table_centre, "table_centre", unit=False))
        object.__setattr__(self, "table_normal", _read_only_vector(self.table_normal, "table_normal", unit=True))
        object.__setattr__(
            self, "table_half_extents_xy", _float_pair(self.table_half_extents_xy, "table_half_extents_xy", True)
        )

    def key(self) -> bytes:
        """Bytes identifying this mount exactly (cache key)."""
        return b"".join(
            (
                self.transform_base_to_world.tobytes(),
                self.transform_camera_to_tool.tobytes(),
                self.table_centre.tobytes(),
                self.table_normal.tobytes(),
                np.array(self.table_half_extents_xy).tobytes(),
            )
        )

    @property
    def transform_table_to_world(self) -> np.ndarray:
        """(4, 4) world ← table: origin at ``table_centre`` (the top face's centre), +z along
        ``table_normal``, x and y the dome frame's (`planner.dome.rotation_z_to`: the smallest
        rotation taking +z onto the normal, so world x, y for a +z normal). The box spans
        ±``table_half_extents_xy`` in x, y and z in [−`TABLE_THICKNESS`, 0] of this frame."""
        from planner.dome import rotation_z_to

        transform = np.eye(4)
        transform[:3, :3] = rotation_z_to(self.table_normal)
        transform[:3, 3] = self.table_centre
        return transform

    def height_above_table(self, points_in_world) -> np.ndarray:
        """(N,) m: signed distance of points (N, 3) world from the table plane, + on the normal's side."""
        points = np.asarray(points_in_world, dtype=np.float64).reshape(-1, 3)
        return (points - self.table_centre) @ self.table_normal


def default_mount() -> RobotMount:
    """The paper's setup: UR10 top-mounted 1.4 m above the table centre, camera on the flange."""
    return RobotMount()


def _wrap_to_pi(angles: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to (-π, π]."""
    return np.pi - np.mod(np.pi - angles, 2.0 * np.pi)


def joint_distance(q_a, q_b) -> float | np.ndarray:
    """Wrap-aware joint-space distance (rad) between configurations, broadcast over leading axes.

    q_a, q_b: (..., 6) rad. Differences of the ±2π joints are wrapped to (-π, π] (such a joint
    reaches either representation of an angle, so the short way round exists); the elbow (±π, it
    cannot pass through ±π) is not wrapped. Returns the Euclidean norm of the differences: a float
    for two (6,) inputs, else an array of the broadcast leading shape.
    """
    delta = np.asarray(q_a, dtype=np.float64) - np.asarray(q_b, dtype=np.float64)
    if delta.shape[-1:] != (6,):
        raise ValueError(f"joint_distance: expected (..., 6) configurations, got shape {delta.shape}")
    delta = np.where(WRAPPED_JOINTS, _wrap_to_pi(delta), delta)
    distance = np.sqrt(np.sum(delta * delta, axis=-1))
    return float(distance) if distance.ndim == 0 else distance


def sigma_jt(joint_distances: np.ndarray, reachable: np.ndarray) -> float:
    """σ_jt of eq. 12 (rad): sqrt of the variance of the joint distances d_ij, i < j reachable.

    joint_distances: (N, N) rad; reachable: (N,) bool. Population variance (ddof = 0). NaN when
    fewer than two views are reachable (no pair).
    """
    distances = np.asarray(joint_distances, dtype=np.float64)
    mask = np.asarray(reachable, dtype=bool)
    if distances.ndim != 2 or distances.shape[0] != distances.shape[1] or mask.shape != distances.shape[:1]:
        raise ValueError(f"sigma_jt: expected (N, N) distances and (N,) reachable, got {distances.shape}, {mask.shape}")
    indices = np.flatnonzero(mask)
    if len(indices) < 2:
        return float("nan")
    rows, cols = np.triu_indices(len(indices), k=1)
    pairs = distances[indices[rows], indices[cols]]
    return float(np.sqrt(np.var(pairs)))


def _as_point(value, name: str) -> np.ndarray:
    point = np.asarray(value, dtype=np.float64).reshape(-1)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"{name}: expected a finite 3-vector (m), got {value!r}")
    return point


class UR10:
    """Pinocchio model + data + collision geometry (coal) of the mounted UR10, built once.

    Not thread-safe (one ``pinocchio.Data`` is reused). All joint vectors are (6,) rad in URDF
    order: shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2, wrist_3.
    """

    def __init__(self, mount: RobotMount | None = None):
        self.mount = default_mount() if mount is None else mount
        urdf_path = ur10_urdf_path()
        package_dirs = _package_dirs(urdf_path)
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        tool_id = self.model.getFrameId(TOOL_FRAME)
        tool = self.model.frames[tool_id]
        # The camera is a frame on the wrist_3 joint, so its Jacobian comes straight from Pinocchio.
        camera_placement = tool.placement * pin.SE3(self.mount.transform_camera_to_tool)
        self.camera_frame_id = self.model.addFrame(
            pin.Frame(CAMERA_FRAME, tool.parentJoint, tool_id, camera_placement, pin.FrameType.OP_FRAME)
        )
        self.tool_frame_id = tool_id
        self.base_frame_id = self.model.getFrameId("base")
        self.data = self.model.createData()
        self.lower_limits = self.model.lowerPositionLimit.copy()
        self.upper_limits = self.model.upperPositionLimit.copy()

        self.collision_model = pin.buildGeomFromUrdf(
            self.model, str(urdf_path), pin.GeometryType.COLLISION, package_dirs=package_dirs
        )
        self._add_table()
        self._add_collision_pairs()
        self.collision_data = pin.GeometryData(self.collision_model)

        self._transform_world_to_base = np.linalg.inv(self.mount.transform_base_to_world)
        pin.framesForwardKinematics(self.model, self.data, HOME_CONFIGURATION)
        home_camera_in_base = self.data.oMf[self.camera_frame_id].translation
        self._home_camera_azimuth = math.atan2(home_camera_in_base[1], home_camera_in_base[0])

    # -- construction helpers -------------------------------------------------------------
    def _add_table(self) -> None:
        import coal

        half_x, half_y = self.mount.table_half_extents_xy
        box = coal.Box(2.0 * half_x, 2.0 * half_y, TABLE_THICKNESS)
        # The model lives in base_link coordinates, so the table is placed there (universe joint):
        # base_link ← table ← box centre (half the thickness below the top face).
        box_centre_in_table = np.eye(4)
        box_centre_in_table[2, 3] = -0.5 * TABLE_THICKNESS
        placement = pin.SE3(
            np.linalg.inv(self.mount.transform_base_to_world)
            @ self.mount.transform_table_to_world
            @ box_centre_in_table
        )
        self.collision_model.addGeometryObject(pin.GeometryObject(TABLE_GEOMETRY, 0, 0, placement, box))

    def _geometry_id(self, link: str) -> int:
        return self.collision_model.getGeometryId(link if link == TABLE_GEOMETRY else f"{link}_0")

    def _add_collision_pairs(self) -> None:
        pairs = list(SELF_COLLISION_PAIRS) + [(link, TABLE_GEOMETRY) for link in TABLE_COLLISION_LINKS]
        for first, second in pairs:
            ids = self._geometry_id(first), self._geometry_id(second)
            if max(ids) >= len(self.collision_model.geometryObjects):
                raise RuntimeError(f"collision geometry missing for pair {first}, {second}")
            self.collision_model.addCollisionPair(pin.CollisionPair(*ids))

    # -- kinematics -----------------------------------------------------------------------
    def camera_pose(self, q) -> np.ndarray:
        """(4, 4) world ← camera at configuration q (6,) rad."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        return self.mount.transform_base_to_world @ self.data.oMf[self.camera_frame_id].homogeneous

    def link_poses(self, q) -> dict[str, np.ndarray]:
        """World ← link (4, 4) of every URDF link at q (6,) rad, e.g. for drawing the arm."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        return {
            frame.name: self.mount.transform_base_to_world @ self.data.oMf[index].homogeneous
            for index, frame in enumerate(self.model.frames)
            if frame.type == pin.FrameType.BODY and frame.name != "world"  # URDF "world" is not ours
        }

    def tool_pose_in_ur_base(self, q) -> np.ndarray:
        """(4, 4) base ← tool0 (the UR controller's base frame, as ur-analytic-ik)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        return (self.data.oMf[self.base_frame_id].inverse() * self.data.oMf[self.tool_frame_id]).homogeneous

    def within_limits(self, q) -> bool:
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.lower_limits) and np.all(q <= self.upper_limits))

    def in_collision(self, q) -> bool:
        """True if q (6,) rad puts two checked links, or a link and the table, in contact.

        Pairs: ``SELF_COLLISION_PAIRS`` (MoveIt-style pruning: adjacent / in contact at home /
        never in contact are skipped) and every moving link against the table box.
        """
        return bool(
            pin.computeCollisions(
                self.model, self.data, self.collision_model, self.collision_data, np.asarray(q, dtype=np.float64), True
            )
        )

    def colliding_pairs(self, q) -> list[tuple[str, str]]:
        """Names of the checked geometry pairs in contact at q (diagnostics)."""
        pin.computeCollisions(
            self.model, self.data, self.collision_model, self.collision_data, np.asarray(q, dtype=np.float64), False
        )
        names = [g.name for g in self.collision_model.geometryObjects]
        return [
            (names[pair.first], names[pair.second])
            for pair, result in zip(
                self.collision_model.collisionPairs, self.collision_data.collisionResults, strict=True
            )
            if result.isCollision()
        ]

    def _look_at_in_base(self, position_in_world, target_in_world) -> tuple[np.ndarray, np.ndarray]:
        """Desired camera position and unit optical axis in base_link coordinates."""
        rotation = self._transform_world_to_base[:3, :3]
        position_in_base = rotation @ position_in_world + self._transform_world_to_base[:3, 3]
        target_in_base = rotation @ target_in_world + self._transform_world_to_base[:3, 3]
        axis = target_in_base - position_in_base
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            raise ValueError("solve_view: camera position and target coincide")
        return position_in_base, axis / norm

    def solve_view(self, position_in_world, target_in_world, q_seed) -> tuple[np.ndarray, bool, float, float]:
        """DLS IK for the look-at task: camera at ``position_in_world``, axis through the target.

        position_in_world, target_in_world: (3,) m, world frame; q_seed: (6,) rad.
        Returns (q (6,) rad, converged, position error (m), axis error (rad)). q is the last
        iterate (not wrapped, not limit- or collision-checked; see `solve_views`).
        """
        position_in_base, axis_in_base = self._look_at_in_base(
            _as_point(position_in_world, "position_in_world"), _as_point(target_in_world, "target_in_world")
        )
        q = np.array(q_seed, dtype=np.float64).reshape(6)
        return self._solve(position_in_base, axis_in_base, q)

    def _solve(self, position_des: np.ndarray, axis_des: np.ndarray, q: np.ndarray):
        # Hot loop (~20 µs per step): plain floats and LAPACK's dposv instead of np.cross and
        # np.linalg.solve, whose per-call overhead on 3- and 5-vectors dominated the step.
        model, data, frame_id = self.model, self.data, self.camera_frame_id
        local_world_aligned = pin.LOCAL_WORLD_ALIGNED
        zx, zy, zz = (float(v) for v in axis_des)
        error = np.empty(5)
        task = np.empty((5, 6))
        identity = np.eye(5)
        history: list[float] = []
        for iteration in range(MAX_ITERATIONS + 1):
            # computeFrameJacobian runs the forward kinematics of q; the frame placement follows.
            jacobian = pin.computeFrameJacobian(model, data, q, frame_id, local_world_aligned)
            placement = pin.updateFramePlacement(model, data, frame_id)
            rotation = placement.rotation
            ax, ay, az = rotation[0, 2], rotation[1, 2], rotation[2, 2]
            position_error = position_des - placement.translation
            cx, cy, cz = ay * zz - az * zy, az * zx - ax * zz, ax * zy - ay * zx  # z × z_des
            sine = math.sqrt(cx * cx + cy * cy + cz * cz)
            angle = math.atan2(sine, ax * zx + ay * zy + az * zz)
            position_norm = math.sqrt(float(position_error @ position_error))
            if position_norm < POSITION_TOLERANCE and angle < AXIS_TOLERANCE:
                return q, True, position_norm, angle
            if iteration == MAX_ITERATIONS:
                break
            history.append(position_norm + angle)
            if len(history) > STALL_WINDOW and history[-1] > STALL_RATIO * history[-1 - STALL_WINDOW]:
                break  # stagnated: a local minimum of the error, the view is out of reach from here
            tangent = rotation[:, :2].T  # camera x, y: the (I − z zᵀ) projection, roll left free
            if sine > 1e-12:
                rotation_error = np.array((cx, cy, cz)) * (angle / sine)
            else:  # aligned, or exactly opposite: rotate about the camera x axis
                rotation_error = rotation[:, 0] * angle
            task[:3] = jacobian[:3]
            np.dot(tangent, jacobian[3:], out=task[3:])
            error[:3] = position_error
            error[3:] = tangent @ rotation_error
            damping = 0.5 * float(error @ error) + DAMPING_FLOOR
            # J Jᵀ + λ² I is symmetric positive definite: Cholesky solve.
            _, weights, info = _dposv(task @ task.T + damping * identity, error)
            if info != 0:
                break
            step = task.T @ weights
            step_norm = math.sqrt(float(step @ step))
            if step_norm > MAX_STEP:
                step *= MAX_STEP / step_norm
            q = q + step
        return q, False, position_norm, angle

    def limit_representative(self, q, q_reference) -> np.ndarray | None:
        """Shift each joint of q by a multiple of 2π (same pose) to the value within the limits
        nearest to q_reference; None if some joint has no representative within the limits."""
        q = np.asarray(q, dtype=np.float64)
        turns = np.round((np.asarray(q_reference, dtype=np.float64) - q) / (2.0 * np.pi))
        candidate = q + 2.0 * np.pi * turns
        for _ in range(2):  # a nearest representative outside the limits: step one turn inwards
            candidate = np.where(candidate > self.upper_limits, candidate - 2.0 * np.pi, candidate)
            candidate = np.where(candidate < self.lower_limits, candidate + 2.0 * np.pi, candidate)
        return candidate if self.within_limits(candidate) else None

    def home_towards(self, position_in_world) -> np.ndarray:
        """HOME_CONFIGURATION with the pan turned so the arm faces ``position_in_world`` (m, world)."""
        position_in_base = (
            self._transform_world_to_base[:3, :3] @ _as_point(position_in_world, "position_in_world")
            + self._transform_world_to_base[:3, 3]
        )
        q = HOME_CONFIGURATION.copy()
        q[0] += math.atan2(position_in_base[1], position_in_base[0]) - self._home_camera_azimuth
        return q


def derive_self_collision_pairs(n_samples: int = 20_000, seed: int = 0) -> tuple[tuple[str, str], ...]:
    """Re-derive ``SELF_COLLISION_PAIRS`` with the rule of "Method notes" (MoveIt-style).

    Keeps a pair of link meshes unless the links are adjacent in the chain (or on one joint), in
    contact at ``HOME_CONFIGURATION``, or in contact in none of ``n_samples`` configurations drawn
    uniformly within the joint limits (numpy default_rng(seed)). ~0.4 ms per sample.
    """
    import coal

    urdf_path = ur10_urdf_path()
    model = pin.buildModelFromUrdf(str(urdf_path))
    geometry = pin.buildGeomFromUrdf(
        model, str(urdf_path), pin.GeometryType.COLLISION, package_dirs=_package_dirs(urdf_path)
    )
    objects = geometry.geometryObjects
    links = [obj.name.removesuffix("_0") for obj in objects]

    def adjacent(i: int, j: int) -> bool:
        a, b = objects[i].parentJoint, objects[j].parentJoint
        return a == b or model.parents[a] == b or model.parents[b] == a

    candidates = [(i, j) for i in range(len(objects)) for j in range(i + 1, len(objects)) if not adjacent(i, j)]
    request = coal.CollisionRequest()
    data = model.createData()

    def in_contact(q: np.ndarray) -> list[bool]:
        pin.updateGeometryPlacements(model, data, geometry, geometry_data, q)
        flags = []
        for i, j in candidates:
            result = coal.CollisionResult()
            coal.collide(
                objects[i].geometry, geometry_data.oMg[i], objects[j].geometry, geometry_data.oMg[j], request, result
            )
            flags.append(result.isCollision())
        return flags

    geometry_data = pin.GeometryData(geometry)
    at_home = in_contact(HOME_CONFIGURATION)
    ever = np.zeros(len(candidates), dtype=bool)
    rng = np.random.default_rng(seed)
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, (n_samples, model.nq)):
        ever |= in_contact(q)
    return tuple(
        (links[i], links[j]) for (i, j), home, seen in zip(candidates, at_home, ever, strict=True) if seen and not home
    )


@dataclass(frozen=True, eq=False)
class ViewKinematics:
    """One arm configuration per dome view, and what the paper needs from them (sec. 5.4).

    joints: (N, 6) float64 rad, NaN rows where unreachable.
    reachable: (N,) bool.
    reasons: per view "" if reachable, else "ik" (did not converge), "joint_limits" or "collision".
    position_error: (N,) m, of the best attempt (also for unreachable views).
    axis_error: (N,) rad, of the best attempt.
    joint_distances: (N, N) rad, wrap-aware (`joint_distance`), NaN where either view is unreachable.
    sigma_jt: rad, σ_jt of eq. 12 (`sigma_jt`), Σ = σ_jt² I.
    """

    joints: np.ndarray
    reachable: np.ndarray
    reasons: tuple[str, ...]
    position_error: np.ndarray
    axis_error: np.ndarray
    joint_distances: np.ndarray
    sigma_jt: float

    @property
    def n_views(self) -> int:
        return len(self.reachable)

    def joint_distance_from(self, index0: int | np.integer) -> np.ndarray:
        """(N,) rad: joint distance from view ``index0`` (0-based) to every view (NaN if unreachable)."""
        return self.joint_distances[int(index0)].copy()


class _LRU:
    """A small explicit least-recently-used cache."""

    def __init__(self, maxsize: int):
        self.maxsize = maxsize
        self._items: collections.OrderedDict = collections.OrderedDict()

    def get(self, key):
        value = self._items.get(key)
        if value is not None:
            self._items.move_to_end(key)
        return value

    def put(self, key, value) -> None:
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


_ROBOTS = _LRU(maxsize=4)  # UR10 per mount.key(): building it loads meshes (~40 ms)
_VIEW_KINEMATICS = _LRU(maxsize=32)  # ViewKinematics per (mount, positions, target, order)


def clear_caches(keep_robots: bool = False) -> None:
    """Forget cached view solutions and, unless ``keep_robots``, the built robots (benchmarks, tests)."""
    if not keep_robots:
        _ROBOTS.clear()
    _VIEW_KINEMATICS.clear()


def robot_for(mount: RobotMount) -> UR10:
    """The UR10 of ``mount``, built once per mount key."""
    robot = _ROBOTS.get(mount.key())
    if robot is None:
        robot = UR10(mount)
        _ROBOTS.put(mount.key(), robot)
    return robot


def _wrist_flipped(q: np.ndarray) -> np.ndarray:
    """The other wrist branch as a seed: (q4 + π, -q5, q6 + π) (exact for a spherical wrist)."""
    flipped = q.copy()
    flipped[3] += np.pi if flipped[3] < 0.0 else -np.pi  # stay inside ±2π
    flipped[4] = -flipped[4]
    flipped[5] += np.pi if flipped[5] < 0.0 else -np.pi
    return flipped


_REASON_RANK = {"ik": 0, "joint_limits": 1, "collision": 2}  # report the failure that got furthest


def _seeds(robot: UR10, joints: np.ndarray, neighbours: list[int], position_in_world: np.ndarray):
    """Seeds in the order tried (lazily: most views succeed from the first).

    The nearest reachable view (warm start, same branch), its wrist flip (views only reachable
    with the wrist on the other side of its q5 = 0 singularity), the home turned towards the
    view, then the next two nearest reachable views. A seed within ``SEED_SPACING`` of one already
    tried is skipped: from there the DLS would only fall into the same local minimum again.
    """

    def candidates():
        if neighbours:
            yield joints[neighbours[0]]
            yield _wrist_flipped(joints[neighbours[0]])
        yield robot.home_towards(position_in_world)
        for neighbour in neighbours[1:]:
            yield joints[neighbour]

    tried: list[np.ndarray] = []
    for seed in candidates():
        if all(joint_distance(seed, other) >= SEED_SPACING for other in tried):
            tried.append(seed)
            yield seed


def _attempt(robot: UR10, position_in_base, axis_in_base, seed):
    """One IK attempt: (q or None, reason, position error, axis error)."""
    q, converged, position_error, axis_error = robot._solve(position_in_base, axis_in_base, seed.copy())
    if not converged:
        return None, "ik", position_error, axis_error
    q = robot.limit_representative(q, seed)
    if q is None:
        return None, "joint_limits", position_error, axis_error
    if robot.in_collision(q):
        return None, "collision", position_error, axis_error
    return q, "", position_error, axis_error


def solve_views(
    positions_in_world: np.ndarray,
    target_in_world: np.ndarray,
    mount: RobotMount | None = None,
    order: np.ndarray | None = None,
) -> ViewKinematics:
    """One IK configuration per view, reachability, joint distances and σ_jt (sec. 5.4).

    positions_in_world: (N, 3) m, camera positions (dome view centres), world frame.
    target_in_world: (3,) m, the point every view looks at.
    mount: the arm's mount (default `default_mount`).
    order: optional (N,) permutation, the sweep order; default: nearest-neighbour sweep from the
        highest view (see "Method notes").
    Reachable = DLS converged (1e-6 m, 1e-6 rad) and within joint limits and collision-free.
    Cached per (mount.key(), positions bytes, target bytes, order bytes); arrays are read-only.
    """
    mount = default_mount() if mount is None else mount
    positions = np.ascontiguousarray(positions_in_world, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or not np.all(np.isfinite(positions)):
        raise ValueError(f"positions_in_world: expected a finite (N, 3) array (m), got shape {positions.shape}")
    target = _as_point(target_in_world, "target_in_world")
    n_views = len(positions)
    if order is not None:
        order = np.asarray(order, dtype=np.int64).reshape(-1)
        if not np.array_equal(np.sort(order), np.arange(n_views)):
            raise ValueError(f"order: expected a permutation of 0..{n_views - 1}")
    key = (
        mount.key(),
        positions.shape,
        positions.tobytes(),
        target.tobytes(),
        None if order is None else order.tobytes(),
    )
    cached = _VIEW_KINEMATICS.get(key)
    if cached is not None:
        return cached
    result = _solve_views(robot_for(mount), positions, target, order)
    _VIEW_KINEMATICS.put(key, result)
    return result


#: Elevations (cosines) equal to 12 decimals tie (then the lower index goes first), so the rounding
#: of another rigid frame cannot reorder views that are level in this one.
ELEVATION_DECIMALS = 12


def highest_first(positions: np.ndarray, target: np.ndarray, table_normal: np.ndarray) -> np.ndarray:
    """(N,) int64: the views (positions (N, 3) m) by decreasing elevation above ``target`` (3,)
    along the unit ``table_normal`` (3,): the cosine of the angle between (view − target) and the
    normal, rounded to `ELEVATION_DECIMALS`; ties by index. The table plane's normal, not world +z,
    so a scene in any rigid frame starts its sweep at the same view."""
    offsets = np.asarray(positions, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    elevation = (offsets @ np.asarray(table_normal, dtype=np.float64)) / np.maximum(
        np.linalg.norm(offsets, axis=1), 1e-12
    )
    return np.lexsort((np.arange(len(offsets)), -np.round(elevation, ELEVATION_DECIMALS)))


def _solve_views(robot: UR10, positions: np.ndarray, target: np.ndarray, order: np.ndarray | None) -> ViewKinematics:
    n_views = len(positions)
    joints = np.full((n_views, 6), np.nan)
    reachable = np.zeros(n_views, dtype=bool)
    reasons = [""] * n_views
    position_error = np.full(n_views, np.nan)
    axis_error = np.full(n_views, np.nan)
    by_height = highest_first(positions, target, robot.mount.table_normal)

    # Prim's sweep: nearest[j] = distance from view j to the closest reachable solved view.
    nearest = np.full(n_views, np.inf)
    visited = np.zeros(n_views, dtype=bool)
    solved: list[int] = []
    for step in range(n_views):
        if order is not None:
            view = int(order[step])
        elif np.isfinite(nearest[~visited]).any():
            candidates = np.flatnonzero(~visited)
            view = int(candidates[np.argmin(nearest[candidates])])
        else:  # nothing reachable yet: the highest unvisited view, from home
            view = int(by_height[~visited[by_height]][0])
        visited[view] = True
        position_in_base, axis_in_base = robot._look_at_in_base(positions[view], target)
        neighbours: list[int] = []
        if solved:
            distances = np.linalg.norm(positions[solved] - positions[view], axis=1)
            neighbours = [solved[i] for i in np.argsort(distances, kind="stable")[:3]]
        best = None
        for seed in _seeds(robot, joints, neighbours, positions[view]):
            q, reason, p_err, a_err = _attempt(robot, position_in_base, axis_in_base, seed)
            if q is not None:
                best = (q, reason, p_err, a_err)
                break
            if (
                best is None
                or _REASON_RANK[reason] > _REASON_RANK[best[1]]
                or (reason == best[1] and p_err + a_err < best[2] + best[3])
            ):
                best = (q, reason, p_err, a_err)
        assert best is not None  # _seeds always yields at least the home seed
        q, reasons[view], position_error[view], axis_error[view] = best
        if q is not None:
            joints[view] = q
            reachable[view] = True
            solved.append(view)
            distance = np.linalg.norm(positions - positions[view], axis=1)
            np.minimum(nearest, distance, out=nearest)

    joint_distances = np.asarray(joint_distance(joints[:, None, :], joints[None, :, :]))  # (N, N): an array
    for array in (joints, reachable, position_error, axis_error, joint_distances):
        array.setflags(write=False)
    return ViewKinematics(
        joints=joints,
        reachable=reachable,
        reasons=tuple(reasons),
        position_error=position_error,
        axis_error=axis_error,
        joint_distances=joint_distances,
        sigma_jt=sigma_jt(joint_distances, reachable),
    )
