"""Cartesian admittance law, per probe-frame axis, discretised exactly at a fixed period.

For each axis ``i`` of the probe frame ``[x, y, z, rx, ry, rz]``::

    M_i e_i'' + D_i e_i' + K_i e_i = u_i

``e`` is the pose error of the probe w.r.t. its reference (m or rad, `kinematics.pose_error`),
``u`` the wrench error ``W_ext - W_set`` (N or N m), ``v = e'`` the admittance velocity (m/s or
rad/s). With the force input held over a period ``dt`` (zero-order hold) the step is the exact
solution of this linear system (matrix exponential), so the response at the samples equals the
continuous one for any ``dt`` and the law is stable at any rate. The velocity it commands for the
coming period is the *mean* velocity of that exact solution, ``(e_{k+1} - e_k) / dt``: a robot that
executes the command moves the error exactly along the continuous trajectory. The error itself is
measured from the robot's pose every cycle, so there is no integrated pose that could drift.

Damping: ``D = 2 zeta sqrt(M K)`` on axes with ``K > 0``; axes with ``K = 0`` (free or
force-regulated) use an explicit damping (N s/m, N m s/rad).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def damping_from_ratio(mass: np.ndarray, stiffness: np.ndarray, ratio: np.ndarray,
                       free_damping: np.ndarray) -> np.ndarray:
    """Per-axis damping: ``2 ratio sqrt(M K)`` where ``K > 0``, ``free_damping`` where ``K == 0``.

    Args:
        mass: virtual mass M per axis (6,) (kg, kg m^2).
        stiffness: stiffness K per axis (6,) (N/m, N m/rad; >= 0).
        ratio: damping ratio per axis (6,).
        free_damping: damping of the axes without stiffness (6,) (N s/m, N m s/rad).

    Returns:
        The damping D per axis (6,).
    """
    mass, stiffness = np.asarray(mass, float), np.asarray(stiffness, float)
    return np.where(stiffness > 0.0, 2.0 * np.asarray(ratio, float) * np.sqrt(mass * stiffness),
                    np.asarray(free_damping, float))


def _axis_transition(m: float, d: float, k: float, dt: float) -> np.ndarray:
    """ZOH transition of [e, v] with input u: the 3x3 matrix expm([[A, B], [0, 0]] dt)."""
    aug = np.array([[0.0, 1.0, 0.0], [-k / m, -d / m, 1.0 / m], [0.0, 0.0, 0.0]])
    return expm(aug * dt)


class AdmittanceLaw:
    """Six decoupled mass-spring-damper axes with an internal velocity state (probe frame)."""

    def __init__(self, dt: float) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self.velocity = np.zeros(6)
        self._gains: tuple | None = None
        self._phi = np.zeros((6, 3, 3))

    def set_gains(self, mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray) -> None:
        """Set per-axis M (> 0), D (> 0), K (>= 0); re-discretises only when they change.

        Args:
            mass: virtual mass M per axis (6,) (kg, kg m^2).
            damping: damping D per axis (6,) (N s/m, N m s/rad).
            stiffness: stiffness K per axis (6,) (N/m, N m/rad).

        Raises:
            ValueError: M <= 0, D <= 0 or K < 0 on some axis.
        """
        key = (tuple(np.asarray(mass, float)), tuple(np.asarray(damping, float)),
               tuple(np.asarray(stiffness, float)))
        if key == self._gains:
            return
        m, d, k = (np.asarray(x, float) for x in key)
        if np.any(m <= 0) or np.any(d <= 0) or np.any(k < 0):
            raise ValueError(f"need M > 0, D > 0, K >= 0; got M={m}, D={d}, K={k}")
        self._phi = np.stack([_axis_transition(m[i], d[i], k[i], self.dt) for i in range(6)])
        self._gains = key

    def step(self, wrench_error: np.ndarray, pose_error: np.ndarray) -> np.ndarray:
        """Advance one period; returns the velocity to command over it (6,), probe frame.

        The internal velocity becomes the exact end-of-period velocity; callers that clamp the command
        afterwards hand the clamped value back with `set_velocity` (anti-windup).

        Args:
            wrench_error: W_ext - W_set (6,) (N, N m), probe frame.
            pose_error: e (6,) (m, rad), probe frame.

        Returns:
            The command velocity (6,) (m/s, rad/s), probe frame.

        Raises:
            RuntimeError: `set_gains` was not called.
        """
        if self._gains is None:
            raise RuntimeError("set_gains() first")
        u = np.asarray(wrench_error, float)
        e = np.asarray(pose_error, float)
        phi = self._phi
        e_next = phi[:, 0, 0] * e + phi[:, 0, 1] * self.velocity + phi[:, 0, 2] * u
        v_next = phi[:, 1, 0] * e + phi[:, 1, 1] * self.velocity + phi[:, 1, 2] * u
        command = (e_next - e) / self.dt
        self.velocity = v_next
        return command

    def set_velocity(self, velocity: np.ndarray) -> None:
        """Overwrite the velocity state (after clamping, stopping or on activation)."""
        self.velocity = np.array(velocity, dtype=float)
