"""Rigid transforms (ROS-free): the one `Pose` of the workspace, and quaternion conversions."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``position`` (3,) m and ``rotation`` (3, 3) of a child frame in a parent.

    Columns of ``rotation`` are the child's axes expressed in the parent frame.
    """

    position: np.ndarray
    rotation: np.ndarray

    @property
    def probe_axis(self) -> np.ndarray:
        """The child's z axis in the parent frame (for the ``probe`` frame: the beam direction)."""
        return self.rotation[:, 2]

    def transform_point(self, point: np.ndarray) -> np.ndarray:
        """Child-frame point(s) (..., 3) -> parent frame."""
        return np.asarray(point) @ self.rotation.T + self.position

    def inverse_transform_point(self, point: np.ndarray) -> np.ndarray:
        """Parent-frame point(s) (..., 3) -> child frame."""
        return (np.asarray(point) - self.position) @ self.rotation

    def compose(self, child: "Pose") -> "Pose":
        """self * child: ``child`` is given in this pose's frame; result in this pose's parent."""
        return Pose(self.transform_point(child.position), self.rotation @ child.rotation)

    def inverse(self) -> "Pose":
        """The inverse transform."""
        return Pose(-self.rotation.T @ self.position, self.rotation.T.copy())

    def quaternion(self) -> np.ndarray:
        """The rotation as a unit quaternion (x, y, z, w)."""
        return Rotation.from_matrix(self.rotation).as_quat()

    @classmethod
    def from_quaternion(cls, position, xyzw) -> "Pose":
        """Pose from a position (3,) and a quaternion (x, y, z, w), normalised first.

        Args:
            position: the position (3,) (m).
            xyzw: the orientation quaternion (x, y, z, w), any non-zero norm.

        Returns:
            The pose.

        Raises:
            ValueError: the position is not 3 finite numbers or the quaternion not 4 finite numbers of
                non-zero norm.
        """
        p = np.asarray(position, dtype=float)
        q = np.asarray(xyzw, dtype=float)
        if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise ValueError(f"pose needs 3 finite coordinates and 4 finite quaternion values, got {p}, {q}")
        if np.linalg.norm(q) < 1e-9:
            raise ValueError("pose quaternion has zero norm")
        return cls(p, Rotation.from_quat(q).as_matrix())
