"""F/T processing: sign convention, tool compensation at many orientations, tare, filter, deadband."""
import math

import numpy as np
import pinocchio as pin
import pytest

from us_admittance.wrench_filter import (ExponentialFilter, WrenchProcessor, check_tare, contact_force, deadband,
                                         external_wrench, tool_gravity_reading, validate_wrench_sample)

MASS, COM = 0.651, np.array([0.0, 0.0, -0.0945])
DOWN = np.diag([1.0, -1.0, -1.0])  # probe z pointing down (world -z)


def random_rotations(n: int, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [pin.exp3(rng.normal(size=3) * 1.5) for _ in range(n)]


def test_sign_convention_pressing_reads_positive_and_is_an_external_minus_z():
    """Reading = what the flange exerts on the tool: pressing into tissue with 5 N reads Fz = +5."""
    gravity = tool_gravity_reading(DOWN, MASS, COM)
    reading = gravity + np.array([0, 0, 5.0, 0, 0, 0])
    ext = external_wrench(reading, gravity)
    assert ext[2] == pytest.approx(-5.0)
    assert contact_force(ext) == pytest.approx(5.0)


def test_weight_reading_with_probe_down_is_minus_mg():
    gravity = tool_gravity_reading(DOWN, MASS, COM)
    np.testing.assert_allclose(gravity, [0, 0, -MASS * 9.81, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("rotation", random_rotations(8))
def test_tool_compensation_at_several_orientations(rotation):
    """A reading made of the tool's weight plus a contact wrench gives back exactly the contact wrench."""
    contact = np.array([0.4, -0.3, -6.0, 0.02, -0.05, 0.01])  # external, probe frame
    proc = WrenchProcessor(MASS, COM, 0.0, 0.004)
    reading = tool_gravity_reading(rotation, MASS, COM) - contact
    compensated, filtered = proc.update(reading, rotation)
    np.testing.assert_allclose(compensated, contact, atol=1e-12)
    np.testing.assert_allclose(filtered, contact, atol=1e-12)


@pytest.mark.parametrize("rotation", random_rotations(4, seed=7))
def test_weight_moment_comes_from_the_centre_of_gravity(rotation):
    """Moment of the weight about the probe origin equals com x force, checked against a lever."""
    w = MASS * (rotation.T @ np.array([0, 0, -9.81]))
    reading = tool_gravity_reading(rotation, MASS, COM)
    np.testing.assert_allclose(reading[3:], -np.cross(COM, w), atol=1e-12)
    tilted = tool_gravity_reading(pin.exp3(np.array([0.5, 0, 0])) @ DOWN, MASS, COM)
    assert abs(tilted[3]) > 0.1  # a tilted tool with its COM above the face has a real moment


def test_wrong_tool_model_leaves_a_residual():
    proc = WrenchProcessor(MASS, COM, 0.0, 0.004)
    reading = tool_gravity_reading(DOWN, 0.35, COM)
    compensated, _ = proc.update(reading, DOWN)
    assert compensated[2] == pytest.approx(-(MASS - 0.35) * 9.81)


def test_tare_bias_is_subtracted():
    proc = WrenchProcessor(MASS, COM, 0.0, 0.004)
    offset = np.array([0.3, 0.1, -0.2, 0.0, 0.01, 0.0])
    reading = tool_gravity_reading(DOWN, MASS, COM) - offset
    proc.bias = proc.compensate(reading, DOWN)
    np.testing.assert_allclose(proc.compensate(reading, DOWN), 0.0, atol=1e-12)


def test_check_tare_refuses_contact_or_reversed_sign():
    assert check_tare(np.array([0.1, 0.2, 0.3, 0, 0, 0]), 1.0) is None
    assert "tare refused" in check_tare(np.array([0, 0, -4.0, 0, 0, 0]), 1.0)
    # a sensor with the opposite sign at rest: the compensation doubles the weight instead of removing it
    gravity = tool_gravity_reading(DOWN, MASS, COM)
    assert check_tare(external_wrench(-gravity, gravity), 1.0) is not None


def test_exponential_filter_step_response_and_pass_through():
    f = ExponentialFilter(0.01, 0.004)
    alpha = 1 - math.exp(-0.4)
    f.update(np.zeros(6))
    for n in range(1, 6):
        y = f.update(np.ones(6))
        np.testing.assert_allclose(y, 1 - (1 - alpha) ** n)
    passthrough = ExponentialFilter(0.0, 0.004)
    passthrough.update(np.zeros(6))
    np.testing.assert_allclose(passthrough.update(np.full(6, 3.0)), 3.0)


def test_filter_reset_forgets():
    f = ExponentialFilter(0.05, 0.004)
    f.update(np.full(6, 10.0))
    f.reset()
    np.testing.assert_allclose(f.update(np.ones(6)), 1.0)


def test_deadband_is_soft_and_symmetric():
    out = deadband(np.array([0.1, -0.1, 0.5, -0.5, 0.2, 0.0]), 0.2)
    np.testing.assert_allclose(out, [0, 0, 0.3, -0.3, 0, 0])


@pytest.mark.parametrize("values, frame, expected", [
    ([0, 0, 1, 0, 0, 0], "probe", None),
    ([0, 0, 1, 0, 0, 0], "ft_sensor", "frame_id"),
    ([0, 0, 1, 0, 0], "probe", "shape"),
    ([0, 0, float("nan"), 0, 0, 0], "probe", "not finite"),
    ([0, float("inf"), 0, 0, 0, 0], "probe", "not finite"),
])
def test_validate_wrench_sample(values, frame, expected):
    why = validate_wrench_sample(np.array(values, dtype=float), frame)
    if expected is None:
        assert why is None
    else:
        assert expected in why
