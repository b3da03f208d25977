"""The library's default hyper-parameters are the reviewed constants of us_promp_core.defaults.

Their provenance is the study's selection (results/study/selected_params.json at commit 55eb347);
the constants are copied, not read, so re-running the study cannot change these tests. Adopting a
new selection means editing defaults.py and the reviewed values below together.
"""
import pytest

from us_promp_core import INTERVAL_DEFAULTS, IPROMP_DEFAULTS, IntervalIProMP, IProMP
from us_promp_core.basis import default_width
from us_promp_core.defaults import IntervalDefaults, IProMPDefaults


def test_reviewed_values():
    assert IPROMP_DEFAULTS == IProMPDefaults(n_basis=15, width=4.0, ridge=1e-6, cov_reg=1e-5)
    assert INTERVAL_DEFAULTS == IntervalDefaults(
        n_basis=15, upper_width=4.0, lower_width=0.5, upper_ridge=1e-6, lower_ridge=1.0,
        cov_reg=1e-5, gamma=10.0, alpha0=0.5,
    )


def test_ipromp_uses_the_constants():
    plain = IProMP()
    assert plain.n_basis == IPROMP_DEFAULTS.n_basis
    assert plain.width == pytest.approx(IPROMP_DEFAULTS.width * default_width(IPROMP_DEFAULTS.n_basis))
    assert (plain.ridge, plain.cov_reg) == (IPROMP_DEFAULTS.ridge, IPROMP_DEFAULTS.cov_reg)


def test_interval_uses_the_constants():
    d = INTERVAL_DEFAULTS
    spacing = default_width(d.n_basis)
    interval = IntervalIProMP()
    assert interval.n_basis == d.n_basis
    assert interval.upper.width == pytest.approx(d.upper_width * spacing)
    assert interval.lower.width == pytest.approx(d.lower_width * spacing)
    assert (interval.upper.ridge, interval.lower.ridge) == (d.upper_ridge, d.lower_ridge)
    assert interval.upper.cov_reg == d.cov_reg and interval.lower.cov_reg == d.cov_reg
    assert (interval.gamma, interval.alpha0) == (d.gamma, d.alpha0)


def test_default_widths_follow_n_basis():
    """Widths are in centre spacings: a model with another N scales them."""
    assert IProMP(n_basis=11).width == pytest.approx(IPROMP_DEFAULTS.width / 10)
    interval = IntervalIProMP(n_basis=11)
    assert interval.upper.width == pytest.approx(INTERVAL_DEFAULTS.upper_width / 10)
    assert interval.lower.width == pytest.approx(INTERVAL_DEFAULTS.lower_width / 10)
