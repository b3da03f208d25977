"""Control modes, what each does per probe axis, and the ramped force setpoint.

All three modes regulate the contact force along the probe axis (z, stiffness 0, setpoint F_d)
while in contact; they differ in the other five axes and in what they do out of contact:

==============  ======================================  ====================================
mode            in contact                              contact lost (force < contact_lost)
==============  ======================================  ====================================
hand_guiding    x, y free under the hand; rx, ry free     same; z speed into tissue capped at
                with low damping, so the contact torque  the approach speed
                rolls the probe normal to the surface
tracking        stiffness towards /scan/target_pose;     x, y and rotations stop; z
                its probe-axis component is replaced     approaches at <= the approach speed
                by force regulation
hold            stiffness towards the pose on entry      everything stops (hold never seeks
                                                         contact)
==============  ======================================  ====================================
"""
from __future__ import annotations

import enum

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
        """Move at most ``rate * dt`` towards ``target``; returns the new setpoint.

        Args:
            target: the force the setpoint ramps to (N).
            dt: the period (s).

        Returns:
            The new setpoint (N).
        """
        step = self.rate * dt
        self.value += float(np.clip(target - self.value, -step, step))
        return self.value
