"""The mounted UR10's kinematic chain as arrays: forward kinematics of many configurations at
once (numpy, no per-configuration call into pinocchio), for the swept-volume checks and the
camera's path over a move.

Read once per mount from the pinocchio model (`joint_chain`); equal to pinocchio's ``oMi`` (and
the camera frame's ``oMf``) mapped to world — tested against `planner.cell.robot.UR10.camera_pose`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.cell.robot import UR10

_AXES = ("RX", "RY", "RZ")


@dataclass(frozen=True, eq=False)
class JointChain:
    """The chain of one mounted UR10 (J = 7 pinocchio joints, joint 0 the fixed base_link).

    transform_base_to_world: (4, 4) world ← base_link. parents: (J,) int64 parent joint.
    rotation_joint_to_parent, translation_joint_in_parent: (J, 3, 3), (J, 3) m, the URDF joint
    placements (parent ← joint at q = 0). axis_index: (J,) int64, the joint rotates about its
    frame's x, y or z axis (0, 1, 2; −1 for joint 0). q_index: (J,) int64, the entry of q driving
    the joint (−1 for joint 0). camera_joint: the joint carrying the camera frame;
    camera_in_joint: (3,) m, the camera frame's origin in that joint's frame.
    """

    transform_base_to_world: np.ndarray
    parents: np.ndarray
    rotation_joint_to_parent: np.ndarray
    translation_joint_in_parent: np.ndarray
    axis_index: np.ndarray
    q_index: np.ndarray
    camera_joint: int
    camera_in_joint: np.ndarray


_CHAINS: dict[bytes, JointChain] = {}


def _joint_axis(joint) -> int:
    """0, 1, 2: the joint rotates about its frame's x, y, z axis (pinocchio RX, RY, RZ)."""
    name = joint.shortname().removeprefix("JointModel")
    if name not in _AXES:
        raise ValueError(f"planner.cell.joint_chain: unsupported joint type {joint.shortname()} (RX, RY, RZ only)")
    return _AXES.index(name)


def joint_chain(robot: UR10) -> JointChain:
    """The `JointChain` of ``robot`` (read once per mount)."""
    key = robot.mount.key()
    chain = _CHAINS.get(key)
    if chain is not None:
        return chain
    model = robot.model
    n_joints = model.njoints
    axis_index = np.full(n_joints, -1, dtype=np.int64)
    q_index = np.full(n_joints, -1, dtype=np.int64)
    for j in range(1, n_joints):
        axis_index[j] = _joint_axis(model.joints[j])
        q_index[j] = model.joints[j].idx_q
    camera = model.frames[robot.camera_frame_id]
    chain = JointChain(
        np.array(robot.mount.transform_base_to_world),
        np.array([model.parents[j] for j in range(n_joints)], dtype=np.int64),
        np.array([model.jointPlacements[j].rotation for j in range(n_joints)]),
        np.array([model.jointPlacements[j].translation for j in range(n_joints)]),
        axis_index,
        q_index,
        int(camera.parentJoint),
        np.array(camera.placement.translation, dtype=np.float64),
    )
    _CHAINS[key] = chain
    return chain


def _rotate_about_axis(frame: np.ndarray, axis_index: int, angles: np.ndarray) -> np.ndarray:
    """(S, 3, 3) frame @ R_k(angle) for frames (S, 3, 3), the coordinate axis k = ``axis_index`` and
    angles (S,) rad. Only the other two columns i, j = k + 1, k + 2 (mod 3) change (R_k's entries
    [i,i] = [j,j] = cos, [j,i] = sin, [i,j] = −sin): col_i ← cos·col_i + sin·col_j, col_j ← cos·col_j
    − sin·col_i."""
    i, j = (axis_index + 1) % 3, (axis_index + 2) % 3
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    rotated = frame.copy()
    rotated[:, :, i] = cos * frame[:, :, i] + sin * frame[:, :, j]
    rotated[:, :, j] = cos * frame[:, :, j] - sin * frame[:, :, i]
    return rotated


def joint_frames(chain: JointChain, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per joint j: world ← joint rotations (S, 3, 3) and origins in world (S, 3) m at q (S, 6) rad."""
    n = len(q)
    rotations = [np.repeat(chain.transform_base_to_world[None, :3, :3], n, axis=0)]
    translations = [np.repeat(chain.transform_base_to_world[None, :3, 3], n, axis=0)]
    for j in range(1, len(chain.parents)):
        parent = int(chain.parents[j])
        rows = rotations[parent].reshape(-1, 3)  # (3S, 3): one BLAS product per constant matrix
        translations.append(translations[parent] + (rows @ chain.translation_joint_in_parent[j]).reshape(n, 3))
        placed = (rows @ chain.rotation_joint_to_parent[j]).reshape(n, 3, 3)
        rotations.append(_rotate_about_axis(placed, int(chain.axis_index[j]), q[:, chain.q_index[j]]))
    return rotations, translations


def camera_positions_in_world(chain: JointChain, q) -> np.ndarray:
    """(S, 3) m: the camera frame's origin in world at each configuration q (S, 6) rad (or (6,))."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    rotations, translations = joint_frames(chain, q)
    joint = chain.camera_joint
    return rotations[joint] @ chain.camera_in_joint + translations[joint]
