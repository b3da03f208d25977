"""The closing stage: the area parabola finds a sphere's centre, and the controller centres a synthetic seroma."""
import math

import numpy as np
import pytest

from us_common.geometry import Pose
from us_promp_core.navigation import ClosingConfig, Features, ImageClosing, parabola_peak


def section_area(radius: float, distance: float) -> float:
    """Area (m^2) of a sphere's section by a plane at ``distance`` from its centre."""
    return math.pi * max(radius**2 - distance**2, 0.0)


@pytest.mark.parametrize("centre", [-2.7e-3, -0.4e-3, 0.0, 1.1e-3, 2.9e-3])
def test_the_parabola_through_three_sections_is_the_centre(centre):
    radius, d, v0 = 0.01, 1.5e-3, 0.3e-3
    areas = [section_area(radius, v - centre) for v in (v0 - d, v0, v0 + d)]
    assert parabola_peak(d, *areas, v0=v0) == pytest.approx(centre, abs=1e-12)


def test_no_peak_without_curvature():
    assert parabola_peak(1e-3, 2.0, 1.0, 0.5) is None


@pytest.mark.parametrize("seroma", [(2.5e-3, -2.0e-3), (-1.0e-3, 3.5e-3), (0.0, 0.2e-3)])
def test_the_closing_centres_a_seroma_near_the_start(seroma):
    """The probe reaches each goal at once; the seroma lies at (lateral, elevation) in the base frame."""
    base = Pose(np.array([0.1, 0.2, 0.3]), np.eye(3))
    closing = ImageClosing(base, ClosingConfig())
    probe, radius = base, 0.009
    for k in range(3000):
        now = k / 30.0
        offset = closing.offsets(probe)
        distance = seroma[1] - offset[1]
        features = Features(now, section_area(radius, distance), seroma[0] - offset[0], 0.02, abs(distance) < radius)
        goal = closing.step(now, features, probe, new_image=True)
        probe = goal
        if closing.done or closing.exhausted:
            break
    assert closing.done and not closing.exhausted
    final = closing.offsets(probe)
    assert final[0] == pytest.approx(seroma[0], abs=1e-3)
    assert final[1] == pytest.approx(seroma[1], abs=0.5e-3)
    assert closing.rounds <= 3


def test_config_is_checked():
    with pytest.raises(ValueError):
        ClosingConfig(min_correction_m=2e-3, probe_offset_m=1e-3)
