"""The library's default hyper-parameters are the ones the study chose on training data."""
import json
from pathlib import Path

import pytest

from us_promp_core import IProMP, IntervalIProMP
from us_promp_core.basis import default_width

SELECTED = Path(__file__).resolve().parents[1] / "results" / "study" / "selected_params.json"


def test_defaults_equal_the_cross_validated_selection():
    chosen = json.loads(SELECTED.read_text())
    ip, iv = chosen["ipromp"], chosen["interval"]
    spacing = default_width(ip["n_basis"])
    plain = IProMP()
    assert plain.n_basis == ip["n_basis"]
    assert plain.width == pytest.approx(ip["width"] * spacing)
    assert (plain.ridge, plain.cov_reg) == (ip["ridge"], ip["cov_reg"])
    interval = IntervalIProMP()
    assert interval.n_basis == iv["n_basis"]
    assert interval.upper.width == pytest.approx(iv["upper_width"] * spacing)
    assert interval.lower.width == pytest.approx(iv["lower_width"] * spacing)
    assert (interval.upper.ridge, interval.lower.ridge) == (iv["upper_ridge"], iv["lower_ridge"])
    assert interval.upper.cov_reg == iv["cov_reg"] and interval.gamma == iv["gamma"]
    assert interval.alpha0 == iv["alpha0"]
