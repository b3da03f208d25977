"""The dimensions a navigation model must have, and the probe-motion <-> pose conversions.

A model for the navigator is trained on the arrays of ``us_demonstrations.dataset``: observed
agent = image features + confidence moment, unobserved agent = the probe motion relative to the
start pose, in the START probe frame (x lateral along the array, y elevation, z beam):
translation R0^T (p - p0) (m) and the rotation vector of R0^T R (rad). The navigator finds its
columns by name in the model's ``dim_names``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose

#: the observed columns, in the order the navigator gives observed values
FEATURE_NAMES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "confidence_moment_normalised")
#: the probe-motion columns (start probe frame)
MOTION_NAMES = ("dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad")
#: motion components that change sign when the scene is mirrored through the start image plane
#: (the probe x-z plane, normal y): the elevation translation and, as a rotation vector is a
#: pseudo-vector, the rotations about x and z
MIRROR_ODD_NAMES = ("dy_m", "rx_rad", "rz_rad")


@dataclass(frozen=True)
class ModelLayout:
    """Where the navigator's quantities sit among a model's dimensions.

    Attributes:
        motion: indices of MOTION_NAMES in the model's dims (6,).
        mirror_sign: (D,) +1, or -1 for the mirror-odd motion dims.
    """

    motion: np.ndarray
    mirror_sign: np.ndarray

    @classmethod
    def of(cls, dim_names: tuple[str, ...], observed_dims: tuple[int, ...]) -> ModelLayout:
        """The layout of a model with these dims.

        Raises:
            ValueError: the observed dims are not FEATURE_NAMES in that order, or a motion dim is missing.
        """
        observed = tuple(dim_names[i] for i in observed_dims)
        if observed != FEATURE_NAMES:
            raise ValueError(f"the model's observed dims are {observed}; the navigator needs {FEATURE_NAMES} "
                             "(the arrays of us_demonstrations.dataset)")
        missing = [n for n in MOTION_NAMES if n not in dim_names]
        if missing:
            raise ValueError(f"the model has no probe-motion dims {missing} (dims: {dim_names})")
        sign = np.array([-1.0 if n in MIRROR_ODD_NAMES else 1.0 for n in dim_names])
        return cls(np.array([dim_names.index(n) for n in MOTION_NAMES]), sign)


def motion_to_pose(start: Pose, motion: np.ndarray) -> Pose:
    """The probe pose (world) of a motion (6,) [d (m), rotation vector (rad)] in the start probe frame."""
    motion = np.asarray(motion, dtype=float)
    return Pose(start.position + start.rotation @ motion[:3],
                start.rotation @ Rotation.from_rotvec(motion[3:]).as_matrix())


def motion_path_rows(start: Pose, motions: np.ndarray) -> np.ndarray:
    """(n, 7) rows [x, y, z, qx, qy, qz, qw] (world) of motions (n, 6) in the start probe frame.

    `motion_to_pose` of each row, batched: a 50-point path costs one rotation conversion, not 50
    (they were most of a learned navigator's time per image).
    """
    motions = np.asarray(motions, dtype=float).reshape(-1, 6)
    if not len(motions):
        return np.zeros((0, 7))
    positions = start.position + motions[:, :3] @ start.rotation.T
    rotations = np.einsum("ij,njk->nik", start.rotation, Rotation.from_rotvec(motions[:, 3:]).as_matrix())
    return np.hstack([positions, Rotation.from_matrix(rotations).as_quat()])


def pose_to_motion(start: Pose, pose: Pose) -> np.ndarray:
    """The motion (6,) of ``pose`` (world) relative to ``start``, in the start probe frame."""
    return np.concatenate([start.rotation.T @ (pose.position - start.position),
                           Rotation.from_matrix(start.rotation.T @ pose.rotation).as_rotvec()])


def pose_array(pose: Pose) -> np.ndarray:
    """[x, y, z, qx, qy, qz, qw] of a pose (m, unit quaternion)."""
    return np.concatenate([pose.position, pose.quaternion()])
