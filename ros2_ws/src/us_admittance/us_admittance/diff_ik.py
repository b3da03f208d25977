"""Differential IK: probe twist (world-aligned) -> 7 joint velocities, within joint limits.

``qdot = J# t + N k (q_posture - q)`` with the damped least-squares inverse
``J# = J^T (J J^T + lambda^2 I)^-1`` and ``N`` the exact null-space projector of ``J``. Joint bounds per cycle:

- velocity: ``|qdot_i| <= scale * vmax_i`` (URDF limits);
- position: within ``margin`` of a limit the velocity towards it falls linearly to zero at the
  limit, so a limit is approached exponentially and never crossed (``q`` itself may start outside;
  then only motion back inside is allowed).

Position bounds are enforced by saturation in the null space: a joint that would break its bound
is fixed at it, its contribution is removed from the task, and the rest is solved again with the
remaining joints (at most 7 passes). Velocity limits then scale the whole vector uniformly, so the
Cartesian direction of motion is kept.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class IkResult:
    """Joint velocities (rad/s) and which limits shaped them."""

    qdot: np.ndarray
    position_limited: tuple[int, ...] = field(default=())  # joints fixed at a position bound
    velocity_scale: float = 1.0  # < 1: scaled down to meet the velocity limits


def damped_pinv_and_null_projector(jacobian: np.ndarray, damping: float, rank_tolerance: float = 1e-6
                                   ) -> tuple[np.ndarray, np.ndarray]:
    """Damped inverse ``J^T (J J^T + lambda^2 I)^-1`` and the exact null-space projector of ``J``.

    Both from one SVD ``J = U S V^T``: ``V diag(s / (s^2 + lambda^2)) U^T`` and ``V0 V0^T`` (``V0``:
    right singular vectors of the singular values below ``rank_tolerance * s_max``). The projector is
    exact, not the damped ``I - J# J``, so posture motion never leaks into the probe twist.

    Args:
        jacobian: J (6, n).
        damping: lambda.
        rank_tolerance: singular values below this times the largest count as zero.

    Returns:
        (damped inverse (n, 6), null-space projector (n, n)).
    """
    u, s, vt = np.linalg.svd(jacobian, full_matrices=True)
    rank = int(np.count_nonzero(s > rank_tolerance * max(float(s[0]), 1e-12))) if s.size else 0
    k = s.size
    pinv = (vt[:k].T * (s / (s * s + damping * damping))) @ u[:, :k].T
    basis = vt[rank:]
    return pinv, basis.T @ basis


class DifferentialIk:
    """Damped least-squares IK with joint position/velocity limits and a null-space posture.

    Args:
        lower: lower joint position limits (rad).
        upper: upper joint position limits (rad).
        velocity_limits: joint velocity limits (rad/s).
        damping: lambda of the damped inverse.
        margin_rad: within this of a position limit the velocity towards it falls linearly to zero
            (rad).
        posture: the posture the null-space motion pulls towards (rad).
        posture_gain: the gain of that pull (1/s).
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, velocity_limits: np.ndarray, *,
                 damping: float, margin_rad: float, posture: np.ndarray, posture_gain: float) -> None:
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.velocity_limits = np.asarray(velocity_limits, dtype=float)
        self.damping = float(damping)
        self.margin = float(margin_rad)
        self.posture = np.asarray(posture, dtype=float)
        self.posture_gain = float(posture_gain)

    def position_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) joint velocity the position limits allow at ``q`` (+-inf outside the margin)."""
        v = self.velocity_limits
        to_upper = (self.upper - q) / self.margin
        to_lower = (q - self.lower) / self.margin
        up = np.where(to_upper < 1.0, v * np.maximum(to_upper, 0.0), np.inf)
        down = np.where(to_lower < 1.0, v * np.maximum(to_lower, 0.0), np.inf)
        return -down, up

    def solve(self, q: np.ndarray, jacobian: np.ndarray, twist: np.ndarray) -> IkResult:
        """Joint velocities for the world-aligned probe ``twist`` [v (m/s); w (rad/s)] at ``q``.

        A joint whose velocity would break its position bound is fixed at the bound and the rest solved
        again; the result is then scaled down uniformly to meet the velocity limits.

        Args:
            q: joint positions (n,) (rad).
            jacobian: the probe Jacobian at ``q`` (6, n), world-aligned.
            twist: the probe twist (6,) [v (m/s); w (rad/s)], world-aligned.

        Returns:
            The joint velocities (rad/s), the joints fixed at a position bound and the velocity scale.
        """
        q = np.asarray(q, dtype=float)
        lo, hi = self.position_bounds(q)
        n = q.size
        qdot = np.zeros(n)
        free = np.ones(n, dtype=bool)
        task = np.asarray(twist, dtype=float).copy()
        posture = self.posture_gain * (self.posture - q)
        limited: list[int] = []
        for _ in range(n):
            idx = np.flatnonzero(free)
            if idx.size == 0:
                break
            jac = jacobian[:, idx]
            pinv, null = damped_pinv_and_null_projector(jac, self.damping)
            sub = pinv @ task + null @ posture[idx]
            over = np.maximum(sub - hi[idx], lo[idx] - sub)  # > 0: bound broken
            worst = int(np.argmax(over))
            if over[worst] <= 1e-12:
                qdot[idx] = sub
                break
            joint = int(idx[worst])
            qdot[joint] = np.clip(sub[worst], lo[joint], hi[joint])
            task = task - jacobian[:, joint] * qdot[joint]
            free[joint] = False
            limited.append(joint)
        ratio = float(np.max(np.abs(qdot) / self.velocity_limits))
        scale = 1.0 if ratio <= 1.0 else 1.0 / ratio
        return IkResult(qdot * scale, tuple(sorted(limited)), scale)
