"""Kinematics of the Panda + F/T sensor + probe with Pinocchio (kinematics only, no dynamics).

The model is the URDF the simulator loads (`us_common.robot_description.panda_probe_urdf_path`);
its inertias are placeholders and are never used. Frames: ``panda_link0`` (= ``world``) is the
base; ``probe`` is the probe-face centre, z along the beam into tissue, x along the array.

Jacobians map the 7 arm joint velocities (rad/s, ``panda_joint1..7`` order) to the probe twist
``[v; w]``: in the world-aligned form, ``v`` is the velocity of the probe origin and ``w`` the
angular velocity, both in world coordinates; in the probe form both are in probe coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from us_common.geometry import Pose

ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
BASE_FRAME = "panda_link0"
PROBE_FRAME = "probe"


@dataclass(frozen=True)
class KinematicState:
    """FK and Jacobian of the probe at one joint configuration."""

    q: np.ndarray
    pose: Pose
    jacobian_world: np.ndarray  # (6, 7), world-aligned twist of the probe frame

    def jacobian_probe(self) -> np.ndarray:
        """(6, 7) Jacobian with the twist in probe coordinates."""
        r_t = self.pose.rotation.T
        out = np.empty_like(self.jacobian_world)
        out[:3] = r_t @ self.jacobian_world[:3]
        out[3:] = r_t @ self.jacobian_world[3:]
        return out


class PandaProbeKinematics:
    """Pinocchio model of the arm; FK and Jacobians of any frame, by default ``probe``.

    Args:
        urdf_path: the arm + probe URDF.
        tip_frame: the frame FK and Jacobians refer to by default.

    Raises:
        ValueError: the URDF's movable joints are not the arm's, or it has no ``tip_frame``.
    """

    def __init__(self, urdf_path: str | Path, tip_frame: str = PROBE_FRAME) -> None:
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        self.data = self.model.createData()
        names = tuple(self.model.names[1:])
        if names != ARM_JOINTS:
            raise ValueError(f"{urdf_path}: expected the movable joints {ARM_JOINTS}, found {names}")
        if not self.model.existFrame(tip_frame):
            raise ValueError(f"{urdf_path}: no frame '{tip_frame}'")
        self.tip_frame = tip_frame
        self._tip_id = self.model.getFrameId(tip_frame)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Movable joints in configuration order."""
        return ARM_JOINTS

    @property
    def lower_limits(self) -> np.ndarray:
        """Joint position lower limits (rad), from the URDF."""
        return self.model.lowerPositionLimit.copy()

    @property
    def upper_limits(self) -> np.ndarray:
        """Joint position upper limits (rad), from the URDF."""
        return self.model.upperPositionLimit.copy()

    @property
    def velocity_limits(self) -> np.ndarray:
        """Joint velocity limits (rad/s), from the URDF."""
        return self.model.velocityLimit.copy()

    def frame_pose(self, q: np.ndarray, frame: str) -> Pose:
        """World pose of any model frame at ``q``.

        Args:
            q: joint positions (rad).
            frame: the model frame's name.

        Returns:
            The frame's pose in world.
        """
        fid = self.model.getFrameId(frame)
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        placement = self.data.oMf[fid]
        return Pose(placement.translation.copy(), placement.rotation.copy())

    def forward(self, q: np.ndarray) -> Pose:
        """World pose of the tip frame at ``q``."""
        return self.frame_pose(q, self.tip_frame)

    def evaluate(self, q: np.ndarray) -> KinematicState:
        """Tip pose and world-aligned Jacobian at ``q`` in one pass."""
        q = np.asarray(q, dtype=float)
        jac = pin.computeFrameJacobian(self.model, self.data, q, self._tip_id, pin.LOCAL_WORLD_ALIGNED)
        placement = self.data.oMf[self._tip_id]
        return KinematicState(q.copy(), Pose(placement.translation.copy(), placement.rotation.copy()), jac.copy())


def pose_error(current: Pose, reference: Pose) -> np.ndarray:
    """Error of ``current`` w.r.t. ``reference`` in probe coordinates: [dp (m); rotation vector (rad)].

    ``dp = R^T (p - p_ref)``; the rotation vector ``r = log(R_ref^T R)`` is the same in the reference
    and the current frame, so the 6-vector is the displacement the admittance spring acts on.

    Args:
        current: the current probe pose (world).
        reference: the reference probe pose (world).

    Returns:
        The error (6,) [m; rad], probe coordinates.
    """
    r = current.rotation
    out = np.empty(6)
    out[:3] = r.T @ (current.position - reference.position)
    out[3:] = pin.log3(reference.rotation.T @ r)
    return out


def displace(pose: Pose, error: np.ndarray) -> Pose:
    """The reference whose `pose_error` from ``pose`` is ``error`` (inverse of `pose_error`).

    Args:
        pose: the current probe pose (world).
        error: the error (6,) [m; rad], probe coordinates.

    Returns:
        The reference pose (world).
    """
    r_ref = pose.rotation @ pin.exp3(-np.asarray(error[3:], dtype=float))
    p_ref = pose.position - pose.rotation @ np.asarray(error[:3], dtype=float)
    return Pose(p_ref, r_ref)


def quaternion_to_matrix(xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> rotation matrix; the quaternion is normalised first."""
    x, y, z, w = np.asarray(xyzw, dtype=float) / np.linalg.norm(xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (x, y, z, w) with w >= 0."""
    q = pin.Quaternion(np.asarray(rotation, dtype=float)).coeffs()  # (x, y, z, w)
    return q if q[3] >= 0 else -q
