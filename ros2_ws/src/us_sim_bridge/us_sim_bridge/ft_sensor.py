"""The 6-axis F/T sensor between flange and probe: sign convention and frame change.

Convention of the reported wrench (``/ft/wrench``, `SimWorld.wrench_probe`):

    the wrench the robot side (flange) exerts on the tool side (sensor body, probe) through the
    ``ft_sensor_joint``, expressed in the ``probe`` frame, moments about the probe origin
    (the centre of the probe face). [Fx, Fy, Fz, Mx, My, Mz] in N and N m.

So, at rest, it balances every other load on the tool: pressing the probe into tissue with 5 N
reads Fz = +5 N; a hand pushing the probe along +x_probe reads Fx < 0; the tool's own weight
reads ``-m g`` (the robot holds it up: Fz = -m*9.81 with the probe pointing straight down).
The admittance controller therefore takes the external wrench on the probe as
``-(reading - gravity_reading)``; `tool_gravity_reading` gives the gravity part.

PyBullet's ``enableJointForceTorqueSensor`` reaction of a fixed joint is exactly the force the
parent exerts on the child, in the child's inertial (centre-of-mass) frame, moments about that
centre of mass; `reaction_to_probe_wrench` moves it to the probe frame and origin.
"""
from __future__ import annotations

import numpy as np

from .vec3 import cross3


def shift_wrench(force: np.ndarray, moment: np.ndarray, from_point: np.ndarray, to_point: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The same wrench with its moment taken about another point.

    Args:
        force: the force (3,) (N).
        moment: the moment (3,) about ``from_point`` (N m).
        from_point: the point the moment is taken about (3,) (m).
        to_point: the new point (3,) (m); all in one frame.

    Returns:
        (force (3,), moment about ``to_point`` (3,)), in the same frame.
    """
    force = np.asarray(force, dtype=float)
    return force, np.asarray(moment, dtype=float) + cross3(np.asarray(from_point) - np.asarray(to_point), force)


def reaction_to_probe_wrench(reaction: np.ndarray, com_rotation_world: np.ndarray, com_position_world: np.ndarray,
                             probe_rotation_world: np.ndarray, probe_position_world: np.ndarray) -> np.ndarray:
    """PyBullet joint reaction (6,) -> the wrench in the probe frame about the probe origin (6,).

    Args:
        reaction: the joint reaction (6,) [force N, moment N m] in the child link's inertial frame.
        com_rotation_world: rotation (3, 3) of the child link's inertial frame in ``world``
            (``getLinkState`` entries 1 and 0 combined with the link frame, i.e. its world COM pose).
        com_position_world: the child link's COM (3,) in ``world`` (m).
        probe_rotation_world: the probe frame's rotation (3, 3) in ``world``.
        probe_position_world: the probe origin (3,) in ``world`` (m).

    Returns:
        [force (N), moment about the probe origin (N m)] (6,), probe frame.
    """
    reaction = np.asarray(reaction, dtype=float)
    r_c = np.asarray(com_rotation_world, dtype=float)
    force_w = r_c @ reaction[:3]
    moment_w = r_c @ reaction[3:]
    force_w, moment_w = shift_wrench(force_w, moment_w, com_position_world, probe_position_world)
    r_p = np.asarray(probe_rotation_world, dtype=float)
    return np.concatenate([r_p.T @ force_w, r_p.T @ moment_w])


def tool_gravity_reading(mass_kg: float, com_in_probe_m: np.ndarray, probe_rotation_world: np.ndarray,
                         gravity_world: np.ndarray = np.array([0.0, 0.0, -9.81])) -> np.ndarray:
    """What the sensor reads at rest, out of contact, from the tool's weight alone (6,, probe frame).

    Args:
        mass_kg: the mass of everything below the measuring joint (kg;
            `us_common.robot_description.ProbeGeometry.tool_mass_kg`).
        com_in_probe_m: its centre of mass (3,) (m, probe frame; ``tool_com_in_probe_m``).
        probe_rotation_world: the probe frame's rotation (3, 3) in ``world``.
        gravity_world: gravity (3,) (m/s^2, world frame).

    Returns:
        [force (N), moment about the probe origin (N m)] (6,), probe frame: minus the weight and
        its moment (the robot balances it).
    """
    r_p = np.asarray(probe_rotation_world, dtype=float)
    weight_probe = r_p.T @ (mass_kg * np.asarray(gravity_world, dtype=float))
    com = np.asarray(com_in_probe_m, dtype=float)
    # the robot balances the weight: force -W, moment about the probe origin -(com x W)
    return np.concatenate([-weight_probe, -cross3(com, weight_probe)])
