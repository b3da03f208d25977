"""Damped least-squares inverse kinematics of a link of a PyBullet body (world frame, SI units).

Used once per reset to place the robot so that the probe sits at the scenario's start pose. The
solver iterates ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with the 6-D pose error ``e`` (position,
rotation vector), pulls the null space towards a rest posture, clamps to the joint limits and
tries several seeds (the arm and wrist turned differently) so any roll of the probe can be reached.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb


@dataclass(frozen=True)
class IkResult:
    """Joint positions (rad) and the remaining errors (m, rad)."""

    q: np.ndarray
    position_error_m: float
    rotation_error_rad: float
    converged: bool


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis * angle (rad) of a rotation matrix (3,)."""
    cos = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    if angle < 1e-9:
        return 0.5 * axis
    if np.pi - angle < 1e-6:  # near pi: take the axis from the symmetric part
        sym = (rotation + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(sym)))
        v = sym[:, k] / np.sqrt(max(sym[k, k], 1e-12))
        return angle * v
    return angle * axis / (2.0 * np.sin(angle))


def link_pose(client: int, body: int, link: int) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) and rotation (3, 3) of a link's URDF frame.

    Args:
        client: the PyBullet physics client id.
        body: the body id.
        link: the link index.

    Returns:
        (position (3,) m, rotation (3, 3)), world frame.
    """
    state = pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    rot = np.array(pb.getMatrixFromQuaternion(state[5], physicsClientId=client)).reshape(3, 3)
    return np.array(state[4]), rot


def _set_joints(client: int, body: int, joints: list[int], q: np.ndarray) -> None:
    for j, value in zip(joints, q):
        pb.resetJointState(body, j, float(value), 0.0, physicsClientId=client)


def _rank(result: IkResult) -> tuple[int, float]:
    """Converged solutions first, then the smallest error."""
    return (0 if result.converged else 1), result.position_error_m + 0.1 * result.rotation_error_rad


def solve_link_pose(client: int, body: int, joints: list[int], link: int, target_position: np.ndarray,
                    target_rotation: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    seeds: list[np.ndarray], rest: np.ndarray, *, position_tol_m: float = 1e-4,
                    rotation_tol_rad: float = 1e-3, max_iterations: int = 300, damping: float = 0.02,
                    null_gain: float = 0.05, stall_iterations: int = 20) -> IkResult:
    """Joint positions that put ``link`` at the target pose (damped least squares, from several seeds).

    The result is the first seed (in the given order) that converges, else the one of smallest
    residual over all seeds. The body's joints are left at the returned solution.

    Args:
        client: the PyBullet physics client id.
        body: the body id.
        joints: all the movable joints of ``body`` (PyBullet's Jacobian spans exactly them).
        link: the link index to place.
        target_position: the link's target position (3,) (m, world frame).
        target_rotation: the link's target rotation (3, 3) (world frame).
        lower: lower joint limits (rad); iterates are clipped to them.
        upper: upper joint limits (rad).
        seeds: the start postures (at least one), tried in order.
        rest: the rest posture the null-space step pulls towards (rad).
        position_tol_m: the position error to converge (m).
        rotation_tol_rad: the rotation error to converge (rad).
        max_iterations: iterations per seed (integer >= 1).
        damping: the damping of the least-squares step.
        null_gain: the gain of the rest-posture pull in the exact null space.
        stall_iterations: iterations without a 0.1 % improvement after which a seed is given up
            (joint limit, out of reach).

    Returns:
        The joint positions (rad), the remaining errors (m, rad) and whether they converged.

    Raises:
        ValueError: no seed, or ``max_iterations`` is not an integer >= 1.
    """
    if len(seeds) == 0:
        raise ValueError("solve_link_pose needs at least one seed posture")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise ValueError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    target_position = np.asarray(target_position, dtype=float)
    target_rotation = np.asarray(target_rotation, dtype=float)
    zeros = [0.0] * len(joints)
    best: IkResult | None = None
    for seed in seeds:
        q = np.clip(np.asarray(seed, dtype=float), lower, upper)
        result = None
        best_error, since_best = np.inf, 0
        for _ in range(max_iterations):
            _set_joints(client, body, joints, q)
            pos, rot = link_pose(client, body, link)
            e = np.concatenate([target_position - pos, rotation_vector(target_rotation @ rot.T)])
            pos_err, rot_err = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            result = IkResult(q.copy(), pos_err, rot_err, pos_err <= position_tol_m and rot_err <= rotation_tol_rad)
            if result.converged:
                break
            error = pos_err + 0.1 * rot_err
            if error < 0.999 * best_error:
                best_error, since_best = error, 0
            else:
                since_best += 1
                if since_best >= stall_iterations:  # stuck (joint limit, out of reach): next seed
                    break
            lin, ang = pb.calculateJacobian(body, link, [0.0, 0.0, 0.0], list(q), zeros, zeros,
                                            physicsClientId=client)
            jac = np.vstack([np.array(lin), np.array(ang)])
            jjt = jac @ jac.T + damping**2 * np.eye(6)
            step = jac.T @ np.linalg.solve(jjt, e)
            # rest-posture pull in the exact null space: it never disturbs the task
            null = np.eye(len(q)) - np.linalg.pinv(jac, rcond=1e-6) @ jac
            step += null @ (null_gain * (rest - q))
            q = np.clip(q + step, lower, upper)
        if best is None or _rank(result) < _rank(best):
            best = result
        if best.converged:
            break
    _set_joints(client, body, joints, best.q)
    return best
