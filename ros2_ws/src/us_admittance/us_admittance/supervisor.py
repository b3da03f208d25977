"""Safety supervisor pieces: input watchdogs, latched faults, workspace, clamps, retraction.

Times are seconds of the controller's clock (sim time in the node). Positions and velocities of
the workspace and of the retraction are in the world frame; the twist clamps act on any frame.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .kinematics import Pose


class Fault(enum.Enum):
    """Latched faults: each stops the controller until `reset`."""

    NONE = "none"
    FORCE_LIMIT = "force_limit"  # contact force above the hard limit: stop, retract, wait
    INTERNAL_NAN = "internal_nan"  # a non-finite value inside the controller: stop, wait
    INTERNAL_ERROR = "internal_error"  # an exception inside the controller: stop, wait


class Watchdog:
    """Freshness of one input stream: fresh while the last valid sample is younger than ``timeout``.

    A sample that was received but rejected (`invalidate`) makes the stream stale at once: a
    broken sensor is never replaced by its last good value, and never by zero.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.last_time: float | None = None

    def feed(self, now: float) -> None:
        """A valid sample arrived at ``now``."""
        self.last_time = float(now)

    def invalidate(self) -> None:
        """An invalid sample arrived: stale until the next valid one."""
        self.last_time = None

    def fresh(self, now: float) -> bool:
        """True while the last valid sample is at most ``timeout`` old (and not from the future)."""
        if self.last_time is None:
            return False
        age = now - self.last_time
        return -self.timeout_s <= age <= self.timeout_s


class FaultLatch:
    """Holds the first fault until `reset`."""

    def __init__(self) -> None:
        self.fault = Fault.NONE
        self.detail = ""

    @property
    def active(self) -> bool:
        """True while a fault is latched."""
        return self.fault is not Fault.NONE

    def trip(self, fault: Fault, detail: str) -> bool:
        """Latch ``fault`` unless one is latched already.

        Args:
            fault: the fault.
            detail: what happened (for the status).

        Returns:
            True if this call latched it.
        """
        if self.active:
            return False
        self.fault, self.detail = fault, detail
        return True

    def reset(self) -> None:
        """Clear the latched fault."""
        self.fault, self.detail = Fault.NONE, ""


@dataclass(frozen=True)
class Workspace:
    """Vertical cylinder over the operation area (world frame, m), plus a tilt limit for targets."""

    center_xy: tuple[float, float]
    radius: float
    z_min: float
    z_max: float
    max_tilt_rad: float

    def contains(self, position: np.ndarray) -> bool:
        """True if ``position`` (world, m) lies inside the cylinder."""
        p = np.asarray(position, dtype=float)
        radial = math.hypot(p[0] - self.center_xy[0], p[1] - self.center_xy[1])
        return radial <= self.radius and self.z_min <= p[2] <= self.z_max

    def target_rejection(self, pose: Pose) -> str | None:
        """Why a target pose is not acceptable (outside the cylinder, probe tilted too far), or None."""
        p = pose.position
        if not self.contains(p):
            return (f"target position {np.round(p, 4).tolist()} m is outside the workspace (cylinder about "
                    f"{list(self.center_xy)} radius {self.radius} m, z in [{self.z_min}, {self.z_max}] m)")
        tilt = math.acos(float(np.clip(-pose.probe_axis[2], -1.0, 1.0)))
        if tilt > self.max_tilt_rad:
            return f"target probe axis is {tilt:.2f} rad from straight down (limit {self.max_tilt_rad} rad)"
        return None

    def limit_velocity(self, position: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, bool]:
        """Remove the outward part of ``velocity`` (world, m/s) at or beyond the boundary.

        Inside the cylinder nothing changes.

        Args:
            position: the probe position (3,) (m, world frame).
            velocity: the probe linear velocity (3,) (m/s, world frame).

        Returns:
            (velocity, True if something was removed).
        """
        p = np.asarray(position, dtype=float)
        v = np.array(velocity, dtype=float)
        hit = False
        radial = np.array([p[0] - self.center_xy[0], p[1] - self.center_xy[1]])
        dist = float(np.linalg.norm(radial))
        if dist >= self.radius and dist > 0.0:
            n = radial / dist
            outward = float(n @ v[:2])
            if outward > 0.0:
                v[:2] -= outward * n
                hit = True
        if p[2] <= self.z_min and v[2] < 0.0:
            v[2], hit = 0.0, True
        if p[2] >= self.z_max and v[2] > 0.0:
            v[2], hit = 0.0, True
        return v, hit


def clamp_norm(vector: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """Scale ``vector`` down to norm ``limit`` if longer.

    Args:
        vector: the vector.
        limit: the largest norm.

    Returns:
        (vector, True if scaled).
    """
    vector = np.asarray(vector, dtype=float)
    norm = math.sqrt(float(vector @ vector))
    if norm <= limit:
        return vector.copy(), False
    return vector * (limit / norm), True


class TwistLimiter:
    """Clamps a twist [v; w] on speed and on change per cycle (acceleration), keeping directions.

    Args:
        max_linear: the largest linear speed (m/s).
        max_angular: the largest angular speed (rad/s).
        max_linear_acc: the largest linear acceleration (m/s^2).
        max_angular_acc: the largest angular acceleration (rad/s^2).
        dt: the control period (s).
    """

    def __init__(self, max_linear: float, max_angular: float, max_linear_acc: float, max_angular_acc: float,
                 dt: float) -> None:
        self.max_linear, self.max_angular = float(max_linear), float(max_angular)
        self.max_linear_step = float(max_linear_acc) * dt
        self.max_angular_step = float(max_angular_acc) * dt

    def limit(self, twist: np.ndarray, previous: np.ndarray) -> tuple[np.ndarray, set[str]]:
        """Clamp ``twist`` in speed, then in acceleration from the ``previous`` command.

        Args:
            twist: the twist (6,) [v (m/s); w (rad/s)].
            previous: the previous command (6,), the same frame.

        Returns:
            (twist, the limits hit: "linear_velocity", "angular_velocity", "linear_acceleration",
            "angular_acceleration").
        """
        hits: set[str] = set()
        out = np.asarray(twist, dtype=float).copy()
        out[:3], hit = clamp_norm(out[:3], self.max_linear)
        if hit:
            hits.add("linear_velocity")
        out[3:], hit = clamp_norm(out[3:], self.max_angular)
        if hit:
            hits.add("angular_velocity")
        step, hit = clamp_norm(out[:3] - previous[:3], self.max_linear_step)
        out[:3] = previous[:3] + step
        if hit:
            hits.add("linear_acceleration")
        step, hit = clamp_norm(out[3:] - previous[3:], self.max_angular_step)
        out[3:] = previous[3:] + step
        if hit:
            hits.add("angular_acceleration")
        return out, hits


def clamp_joint_step(qdot: np.ndarray, max_step_rad: float, dt: float) -> tuple[np.ndarray, bool]:
    """Scale ``qdot`` uniformly so no joint moves more than ``max_step_rad`` in one period.

    Args:
        qdot: joint velocities (rad/s).
        max_step_rad: the largest joint step in one period (rad).
        dt: the period (s).

    Returns:
        (joint velocities, True if scaled).
    """
    qdot = np.asarray(qdot, dtype=float)
    largest = float(np.max(np.abs(qdot))) * dt
    if largest <= max_step_rad:
        return qdot.copy(), False
    return qdot * (max_step_rad / largest), True


class Retraction:
    """After a force fault: move the probe ``distance`` along -z of its fault-time axis, then stop.

    The goal is fixed when the fault latches (position ``p0 - distance * z0``, orientation kept); a
    proportional servo with its speed capped at ``speed`` drives there and reports completion within
    ``TOLERANCE_M``.

    Args:
        start: the probe pose when the fault latched (world).
        distance: how far to retract (m).
        speed: the largest linear speed (m/s).
        max_angular: the largest angular speed of the servo (rad/s).
    """

    GAIN_PER_S = 4.0  # servo gain (1/s): with a 10 mm/s cap the last 2.5 mm are slowed down
    TOLERANCE_M = 1e-4

    def __init__(self, start: Pose, distance: float, speed: float, max_angular: float) -> None:
        self.goal = Pose(start.position - distance * start.probe_axis, start.rotation.copy())
        self.speed = float(speed)
        self.max_angular = float(max_angular)
        self.done = distance <= self.TOLERANCE_M

    def twist(self, pose: Pose) -> np.ndarray:
        """World-aligned twist towards the goal from ``pose``; zero (and ``done``) once there."""
        error = self.goal.position - pose.position
        if self.done or float(np.linalg.norm(error)) <= self.TOLERANCE_M:
            self.done = True
            return np.zeros(6)
        linear, _ = clamp_norm(self.GAIN_PER_S * error, self.speed)
        rot = pin.log3(self.goal.rotation @ pose.rotation.T)  # world coordinates
        angular, _ = clamp_norm(self.GAIN_PER_S * rot, self.max_angular)
        return np.concatenate([linear, angular])

