"""Rigid transforms (ROS-free): the one `Pose` of the workspace, and quaternion conversions."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
        """The rotation as a unit quaternion (x, y, z, w) (`matrix_to_quaternion`)."""
        return matrix_to_quaternion(self.rotation)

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
        return cls(p, quaternion_to_matrix(q))


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation matrix (3, 3).

    Markley's method, branch for branch as scipy's ``Rotation.from_matrix(...).as_quat()`` (so the
    same sign), in scalar arithmetic: about 30 x faster for one matrix, which the 250 Hz loops need.
    """
    m = np.asarray(rotation, dtype=float).tolist()
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    trace = m00 + m11 + m22
    diagonal = (m00, m11, m22)
    largest = max(diagonal)
    if trace > largest:  # on a tie the diagonal branch, as numpy.argmax picks
        q = [m21 - m12, m02 - m20, m10 - m01, 1.0 + trace]
    else:
        i = diagonal.index(largest)
        j, k = (i + 1) % 3, (i + 2) % 3
        q = [0.0, 0.0, 0.0, 0.0]
        q[i] = 1.0 - trace + 2.0 * m[i][i]
        q[j] = m[j][i] + m[i][j]
        q[k] = m[k][i] + m[i][k]
        q[3] = m[k][j] - m[j][k]
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return np.array([v / norm for v in q])


def quaternion_to_matrix(xyzw) -> np.ndarray:
    """The rotation matrix (3, 3) of a quaternion (x, y, z, w) of non-zero norm (normalised first), as
    scipy's ``Rotation.from_quat(...).as_matrix()``, in scalar arithmetic."""
    x, y, z, w = (float(v) for v in xyzw)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array([[xx - yy - zz + ww, 2.0 * (xy - zw), 2.0 * (xz + yw)],
                     [2.0 * (xy + zw), -xx + yy - zz + ww, 2.0 * (yz - xw)],
                     [2.0 * (xz - yw), 2.0 * (yz + xw), -xx - yy + zz + ww]])
