"""Admittance law: exact step responses, steady state K e = F, damping ratio, free axes."""
import math

import numpy as np
import pytest

from us_admittance.admittance_law import AdmittanceLaw, damping_from_ratio


def run_ideal(law: AdmittanceLaw, force: np.ndarray, steps: int) -> np.ndarray:
    """Ideal plant: the commanded velocity is executed exactly, the error is measured back."""
    e = np.zeros(6)
    trace = []
    for _ in range(steps):
        e = e + law.step(force, e) * law.dt
        trace.append(e.copy())
    return np.array(trace)


def continuous_step(m, k, zeta, force, t):
    """Analytic step response of an underdamped m-d-k axis from rest."""
    wn = math.sqrt(k / m)
    wd = wn * math.sqrt(1 - zeta**2)
    return force / k * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))


def test_steady_state_spring_balances_force():
    law = AdmittanceLaw(0.004)
    mass = np.array([2.0, 2.0, 0.5, 0.05, 0.05, 0.05])
    stiffness = np.array([1000.0, 500.0, 200.0, 30.0, 20.0, 10.0])
    law.set_gains(mass, damping_from_ratio(mass, stiffness, np.ones(6), np.ones(6)), stiffness)
    force = np.array([3.0, -2.0, 1.0, 0.3, -0.2, 0.1])
    trace = run_ideal(law, force, 2500)
    np.testing.assert_allclose(stiffness * trace[-1], force, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.8])
@pytest.mark.parametrize("dt", [0.001, 0.004, 0.02])
def test_sampled_response_equals_continuous_one(zeta, dt):
    """Exact discretisation: at the samples the ideal-plant response is the analytic one, any dt."""
    m, k = 2.0, 800.0
    law = AdmittanceLaw(dt)
    mass, stiffness = np.full(6, m), np.full(6, k)
    law.set_gains(mass, damping_from_ratio(mass, stiffness, np.full(6, zeta), np.ones(6)), stiffness)
    steps = int(1.0 / dt)
    trace = run_ideal(law, np.full(6, 4.0), steps)[:, 0]
    t = dt * np.arange(1, steps + 1)
    np.testing.assert_allclose(trace, continuous_step(m, k, zeta, 4.0, t), atol=1e-9)
    overshoot = trace.max() / (4.0 / k) - 1.0 if dt <= 0.004 else None
    if overshoot is not None:  # damping ratio read back from the overshoot
        log_dec = -math.log(overshoot)
        assert log_dec / math.sqrt(math.pi**2 + log_dec**2) == pytest.approx(zeta, abs=0.01)


def test_critical_damping_does_not_overshoot():
    law = AdmittanceLaw(0.004)
    mass, stiffness = np.full(6, 2.0), np.full(6, 1000.0)
    law.set_gains(mass, damping_from_ratio(mass, stiffness, np.ones(6), np.ones(6)), stiffness)
    trace = run_ideal(law, np.full(6, 5.0), 1000)
    assert trace.max() <= 5.0 / 1000.0 * (1 + 1e-9)


def test_free_axis_reaches_force_over_damping_speed():
    law = AdmittanceLaw(0.004)
    mass, damping = np.full(6, 0.5), np.full(6, 100.0)
    law.set_gains(mass, damping, np.zeros(6))
    e = np.zeros(6)
    for _ in range(500):
        v = law.step(np.full(6, 2.0), e)
        e += v * law.dt
    np.testing.assert_allclose(v, 2.0 / 100.0, rtol=1e-9)


def test_stable_where_explicit_euler_is_not():
    """dt far above 2 M / D (explicit Euler would diverge): still converges."""
    law = AdmittanceLaw(0.01)
    mass, damping = np.full(6, 0.01), np.full(6, 300.0)
    law.set_gains(mass, damping, np.zeros(6))
    velocity = None
    for _ in range(100):
        velocity = law.step(np.full(6, 3.0), np.zeros(6))
    np.testing.assert_allclose(velocity, 0.01, rtol=1e-6)


def test_damping_from_ratio_uses_free_damping_where_stiffness_is_zero():
    d = damping_from_ratio(np.array([2.0, 2.0]), np.array([800.0, 0.0]), np.array([0.5, 0.5]), np.array([7.0, 9.0]))
    np.testing.assert_allclose(d, [2 * 0.5 * math.sqrt(1600.0), 9.0])


def test_invalid_gains_are_refused():
    law = AdmittanceLaw(0.004)
    with pytest.raises(ValueError):
        law.set_gains(np.zeros(6), np.ones(6), np.ones(6))
    with pytest.raises(ValueError):
        AdmittanceLaw(0.0)
