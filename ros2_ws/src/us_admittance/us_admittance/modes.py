"""Control modes, what each does per probe axis, and the ramped force setpoint.

All three modes regulate the contact force along the probe axis (z, stiffness 0, setpoint F_d)
while in contact; they differ in the other five axes and in what they do out of contact:

==============  ======================================  ====================================
mode            in contact                              contact lost (force < contact_lost)
==============  ======================================  ====================================
hand_guiding    x, y free under the hand (stiffness 0);  same; z speed into tissue capped at
                rx, ry held (orientation on entry, or    the approach speed
                the contact normal); rz as configured
tracking        stiffness towards /scan/target_pose;     x, y and rotations stop; z
                its probe-axis component is replaced     approaches at <= the approach speed
                by force regulation
hold            stiffness towards the pose on entry      everything stops (hold never seeks
                                                         contact)
==============  ======================================  ====================================
"""
from __future__ import annotations

import enum
import math

import numpy as np

FREE_WHEN_CONTACT_LOST = {  # axes that keep moving out of contact (z then capped at the approach speed)
    "hand_guiding": np.array([True, True, True, True, True, True]),
    "tracking": np.array([False, False, True, False, False, False]),
    "hold": np.array([False, False, False, False, False, False]),
}


class Mode(str, enum.Enum):
    """Controller modes (values are the names used on the ROS side)."""

    HAND_GUIDING = "hand_guiding"
    TRACKING = "tracking"
    HOLD = "hold"

    def moving_axes_without_contact(self) -> np.ndarray:
        """Mask of probe axes [x y z rx ry rz] allowed to move while contact is lost."""
        return FREE_WHEN_CONTACT_LOST[self.value]


class ForceSetpoint:
    """The desired contact force, moved towards its target at a bounded rate (N, N/s)."""

    def __init__(self, rate_n_per_s: float) -> None:
        self.rate = float(rate_n_per_s)
        self.value = 0.0

    def reset(self, value: float) -> None:
        """Start from ``value`` (on activation: the force measured then, so nothing jumps)."""
        self.value = float(value)

    def step(self, target: float, dt: float) -> float:
        """Move at most ``rate * dt`` towards ``target``; returns the new setpoint."""
        step = self.rate * dt
        self.value += float(np.clip(target - self.value, -step, step))
        return self.value


def normal_alignment_error(force_probe: np.ndarray) -> np.ndarray:
    """Rotation error [rx, ry, 0] (rad, probe frame) of the beam from the contact normal.

    The contact force on the probe points out of the tissue, so the beam should point along
    ``-force``. The result is the `kinematics.pose_error` rotation part of the current pose w.r.t.
    a reference whose z axis is ``-force``: a rotational spring on it turns the beam onto the normal.
    """
    f = np.asarray(force_probe[:3], dtype=float)
    norm = float(np.linalg.norm(f))
    if norm == 0.0:
        return np.zeros(3)
    d = -f / norm  # desired beam direction, probe coordinates
    axis = np.array([-d[1], d[0], 0.0])  # z x d
    sin_angle = float(np.linalg.norm(axis))
    if sin_angle < 1e-12:
        return np.zeros(3)
    angle = math.atan2(sin_angle, float(d[2]))
    return -axis / sin_angle * angle
