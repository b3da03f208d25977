"""The image-quality gate: stale inputs, low confidence, and the side that lost contact."""
import numpy as np
import pytest

from us_promp_core.navigation import QualityConfig, QualityGate, Verdict


def summary(coupling: np.ndarray, height: int = 64) -> tuple[float, float]:
    """(mean confidence, moment_normalised) of a map C = coupling(column) x a decay with depth."""
    conf = np.exp(-np.linspace(0.0, 1.0, height))[:, None] * coupling[None, :]
    i = np.arange(height)[:, None] / (height - 1)
    j = np.arange(coupling.size)[None, :] / (coupling.size - 1)
    return float(conf.mean()), float((i * j * conf).mean())


def learned(gate: QualityGate, now: float = 1.0) -> QualityGate:
    good = summary(np.ones(64))
    for _ in range(gate.config.reference_samples):
        assert gate.assess(now, (now, now, now), *good).good
    return gate


def test_stale_inputs_are_named():
    gate = QualityGate(QualityConfig(max_age_s=0.2))
    assert gate.assess(1.0, (None, 1.0, 1.0), 0.5, 0.1).verdict is Verdict.STALE
    quality = gate.assess(1.0, (1.0, 0.75, 1.0), 0.5, 0.1)
    assert quality.verdict is Verdict.STALE and "confidence" in quality.detail
    assert gate.assess(1.0, (0.85, 0.85, 0.85), 0.5, 0.1).verdict is Verdict.GOOD


@pytest.mark.parametrize("side", [-1, 1])
def test_a_gel_gap_on_one_side_is_poor_and_names_that_side(side):
    gate = learned(QualityGate())
    coupling = np.ones(64)
    if side < 0:
        coupling[:24] = 0.0
    else:
        coupling[-24:] = 0.0
    quality = gate.assess(1.0, (1.0, 1.0, 1.0), *summary(coupling))
    assert quality.verdict is Verdict.POOR
    assert quality.lost_side == side
    assert quality.relative_confidence == pytest.approx(40 / 64, rel=1e-6)


def test_a_small_loss_passes_and_an_absolute_floor_applies():
    gate = learned(QualityGate(QualityConfig(min_relative_confidence=0.8, min_confidence=0.05)))
    coupling = np.ones(64)
    coupling[:6] = 0.0  # 9 % of the columns
    assert gate.assess(1.0, (1.0, 1.0, 1.0), *summary(coupling)).good
    assert gate.assess(1.0, (1.0, 1.0, 1.0), 0.01, 0.002).verdict is Verdict.POOR
    assert gate.assess(1.0, (1.0, 1.0, 1.0), float("nan"), 0.1).verdict is Verdict.POOR


def test_a_long_poor_stretch_relearns_the_reference_and_a_short_gap_does_not():
    gate = learned(QualityGate(QualityConfig(relearn_after_s=5.0)))
    coupling = np.ones(64)
    coupling[:30] = 0.0  # a gel gap on the left: poor
    gap = summary(coupling)
    for t in np.arange(1.0, 5.0, 0.1):  # 4 s: still poor, the reference kept
        assert gate.assess(t, (t, t, t), *gap).verdict is Verdict.POOR
    assert gate.assess(5.0, (5.0, 5.0, 5.0), *summary(np.ones(64))).good  # contact back: the stretch ends
    for t in np.arange(5.1, 10.05, 0.1):
        assert gate.assess(t, (t, t, t), *gap).verdict is Verdict.POOR
    assert gate.relearned == 0
    for t in np.arange(10.1, 11.0, 0.1):  # poor since 5.1 s: at 10.1 s the reference is learnt anew, here
        gate.assess(t, (t, t, t), *gap)
    assert gate.relearned == 1
    assert gate.assess(11.0, (11.0, 11.0, 11.0), *gap).good
    assert gate.reference[0] == pytest.approx(gap[0])
    assert gate.assess(11.1, (11.1, 11.1, 11.1), 0.01, 0.002).verdict is Verdict.POOR  # the floor still applies


def test_reset_forgets_the_reference():
    gate = learned(QualityGate())
    assert gate.reference is not None
    gate.reset()
    assert gate.reference is None


def test_bad_config_is_refused():
    with pytest.raises(ValueError):
        QualityConfig(max_age_s=0.0)
