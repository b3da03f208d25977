"""F/T processing: sample check, sign convention, tool gravity compensation, tare, filter, deadband.

Sign convention of the reading (a fact of the interface, fixed by the simulator's
``us_sim_bridge.ft_sensor`` and the real sensor mounting, not a parameter): ``/ft/wrench`` carries
the wrench the *robot side (flange) exerts on the tool* through the sensor, ``[Fx, Fy, Fz, Mx,
My, Mz]`` in N and N m, in the ``probe`` frame, moments about the probe origin (face centre). At
rest it balances every other load on the tool: pressing into tissue with 5 N reads ``Fz = +5``,
and the tool's weight alone reads `tool_gravity_reading` (``Fz = -m g`` with the probe pointing
down).

Inside the controller everything uses the *external* wrench, the one the environment (tissue,
hand) exerts on the probe: ``W_ext = -(reading - tool_gravity_reading)`` (`external_wrench`). The
probe z axis points into the tissue, so pressing gives ``W_ext_z < 0`` and `contact_force` (the
pressing force) is ``-W_ext_z``. `check_tare` refuses a tare that does not look like "tool at
rest, no contact", which is how a reversed sign or a wrong tool model shows up at run time.
"""
from __future__ import annotations

import math

import numpy as np

WRENCH_FRAME = "probe"
GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])  # m/s^2, world z up


def contact_force(wrench: np.ndarray) -> float:
    """Pressing force along the beam (N): ``-Fz`` of an external (environment-on-probe) wrench."""
    return -float(wrench[2])


def validate_wrench_sample(values: np.ndarray, frame_id: str) -> str | None:
    """Why a received wrench sample is unusable (wrong frame, length or non-finite), or None.

    Args:
        values: [Fx, Fy, Fz, Mx, My, Mz] (N, N m).
        frame_id: the sample's frame (must be the probe frame).

    Returns:
        The reason, or None when usable.
    """
    if frame_id != WRENCH_FRAME:
        return f"wrench frame_id '{frame_id}', expected '{WRENCH_FRAME}'"
    values = np.asarray(values, dtype=float)
    if values.shape != (6,):
        return f"wrench has shape {values.shape}, expected (6,)"
    if not np.all(np.isfinite(values)):
        return f"wrench is not finite: {values.tolist()}"
    return None


def tool_gravity_reading(rotation_world_probe: np.ndarray, mass_kg: float, com_probe_m: np.ndarray) -> np.ndarray:
    """What the sensor reads at rest, out of contact, from the tool's weight (6,), probe frame.

    The flange holds the tool up: force ``-W``, moment about the probe origin ``-(c x W)``, with
    ``W = m g`` in probe coordinates.

    Args:
        rotation_world_probe: the probe rotation (3, 3): columns = probe axes in world.
        mass_kg: the mass of everything below the sensor (kg).
        com_probe_m: its centre of gravity (3,) (m, probe frame).

    Returns:
        [force (N), moment (N m)] (6,), probe frame.
    """
    wx, wy, wz = mass_kg * (np.asarray(rotation_world_probe).T @ GRAVITY_WORLD)
    cx, cy, cz = com_probe_m
    return -np.array([wx, wy, wz, cy * wz - cz * wy, cz * wx - cx * wz, cx * wy - cy * wx])


def external_wrench(reading: np.ndarray, gravity_reading: np.ndarray) -> np.ndarray:
    """Wrench the environment exerts on the probe from a reading and its tool-weight part.

    Args:
        reading: the sensor reading (6,) (N, N m), probe frame.
        gravity_reading: the tool-weight part of it (6,) (`tool_gravity_reading`).

    Returns:
        The external wrench (6,) (N, N m), probe frame.
    """
    return -(np.asarray(reading, dtype=float) - gravity_reading)


def deadband(values: np.ndarray, threshold: np.ndarray | float) -> np.ndarray:
    """Soft deadband: zero inside ``+-threshold``, shifted towards zero by it outside (continuous).

    Args:
        values: the values.
        threshold: the deadband half-width, scalar or per value (>= 0).

    Returns:
        The deadbanded values.
    """
    values = np.asarray(values, dtype=float)
    return np.sign(values) * np.maximum(np.abs(values) - threshold, 0.0)


class ExponentialFilter:
    """First-order low-pass ``y += alpha (x - y)``, ``alpha = 1 - exp(-dt / tau)`` (tau = 0: pass).

    Args:
        time_constant_s: tau (s; <= 0 passes the input through).
        dt: the sample period (s).
    """

    def __init__(self, time_constant_s: float, dt: float) -> None:
        self.alpha = 1.0 if time_constant_s <= 0.0 else 1.0 - math.exp(-dt / time_constant_s)
        self.state: np.ndarray | None = None

    def reset(self, value: np.ndarray | None = None) -> None:
        """Forget the past; the next sample (or ``value``) becomes the output."""
        self.state = None if value is None else np.array(value, dtype=float)

    def update(self, sample: np.ndarray) -> np.ndarray:
        """Filter one sample; returns the new output."""
        sample = np.asarray(sample, dtype=float)
        if self.state is None:
            self.state = sample.copy()
        else:
            self.state = self.state + self.alpha * (sample - self.state)
        return self.state.copy()


def check_tare(bias: np.ndarray, max_force_n: float) -> str | None:
    """Why a measured tare bias must not be used (force part above ``max_force_n``), or None.

    Args:
        bias: the bias (6,) (N, N m) measured at rest after tool compensation.
        max_force_n: the largest force magnitude accepted (N).

    Returns:
        The reason (probe in contact, wrong tool mass / centre, reversed sign), or None.
    """
    magnitude = float(np.linalg.norm(bias[:3]))
    if magnitude > max_force_n:
        return (f"tare refused: {magnitude:.2f} N at rest after tool compensation exceeds {max_force_n} N "
                "(probe in contact, wrong tool.mass_kg/tool.com_m, or a reversed wrench sign)")
    return None


class WrenchProcessor:
    """Sensor reading -> external wrench (tool weight and tare bias removed) and its filtered value.

    Args:
        tool_mass_kg: the mass of everything below the sensor (kg).
        tool_com_m: its centre of gravity (3,) (m, probe frame).
        time_constant_s: the low-pass time constant (s).
        dt: the control period (s).
    """

    def __init__(self, tool_mass_kg: float, tool_com_m: np.ndarray, time_constant_s: float, dt: float) -> None:
        self.tool_mass_kg = float(tool_mass_kg)
        self.tool_com_m = np.asarray(tool_com_m, dtype=float)
        self.bias = np.zeros(6)
        self.filter = ExponentialFilter(time_constant_s, dt)

    def compensate(self, reading: np.ndarray, rotation_world_probe: np.ndarray) -> np.ndarray:
        """External wrench on the probe, minus the tare bias (probe frame, N / N m).

        Args:
            reading: the sensor reading (6,) (N, N m), probe frame.
            rotation_world_probe: the probe rotation (3, 3) in world.

        Returns:
            The compensated external wrench (6,), probe frame.
        """
        gravity = tool_gravity_reading(rotation_world_probe, self.tool_mass_kg, self.tool_com_m)
        return external_wrench(reading, gravity) - self.bias

    def update(self, reading: np.ndarray, rotation_world_probe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control cycle: (external wrench, filtered external wrench).

        Args:
            reading: the sensor reading (6,) (N, N m), probe frame.
            rotation_world_probe: the probe rotation (3, 3) in world.

        Returns:
            (compensated external wrench (6,), its low-pass filtered value (6,)), probe frame.
        """
        compensated = self.compensate(reading, rotation_world_probe)
        return compensated, self.filter.update(compensated)
