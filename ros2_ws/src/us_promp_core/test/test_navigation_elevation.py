"""The mirror ambiguity: mirrored demonstrations, the side-canonical set, the exploratory decision."""
import numpy as np
import pytest

from us_promp_core.navigation import ElevationProbe, ElevationProbeConfig, canonical_side, mirror
from us_promp_core.navigation.elevation import ProbeStage

NAMES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "confidence_moment_normalised",
         "dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad")


def test_mirror_negates_elevation_and_the_rotations_about_x_and_z():
    row = np.arange(1.0, 11.0)[None, :]
    np.testing.assert_array_equal(mirror(row, NAMES)[0], [1, 2, 3, 4, 5, -6, 7, -8, 9, -10])
    np.testing.assert_array_equal(mirror(mirror(row, NAMES), NAMES), row)


def test_canonical_side_puts_every_demo_on_positive_elevation():
    rng = np.random.default_rng(0)
    demos = [rng.normal(size=(20, 10)) for _ in range(6)]
    out = canonical_side(demos, NAMES)
    for before, after in zip(demos, out):
        assert after[-1, 5] >= 0
        expected = before if before[-1, 5] >= 0 else mirror(before, NAMES)
        np.testing.assert_array_equal(after, expected)
    with pytest.raises(ValueError, match="dy_m"):
        canonical_side(demos, NAMES[:5] + ("x",) * 5)


def section_area(offset_m: float, radius_m: float = 0.01) -> float:
    """Area of a sphere's section by a plane at ``offset_m`` from its centre (m^2)."""
    return float(np.pi * max(radius_m**2 - offset_m**2, 0.0))


def explore(seroma_elevation_m: float, config: ElevationProbeConfig = ElevationProbeConfig()) -> ElevationProbe:
    """Run the probe on an ideal plant: the probe is where it is told, images at 30 Hz."""
    probe = ElevationProbe(config)
    y, t = 0.0, 0.0
    while probe.stage is not ProbeStage.DONE and t < 20.0:
        y = probe.step(t, y, section_area(seroma_elevation_m - y))
        t += 1.0 / 30.0
    assert probe.stage is ProbeStage.DONE
    return probe


@pytest.mark.parametrize("elevation_mm", [1.5, 4.0, 7.0, 9.5])
def test_the_excursion_finds_the_side_of_a_mirrored_pair(elevation_mm):
    plus, minus = explore(elevation_mm * 1e-3), explore(-elevation_mm * 1e-3)
    assert (plus.side, minus.side) == (1, -1)
    assert plus.areas["plus"] > plus.areas["minus"]


def test_a_seroma_in_the_plane_needs_no_side():
    assert explore(0.0).side == 1  # equal areas: either side is right


def test_a_leg_that_cannot_arrive_is_measured_where_it_is():
    probe = ElevationProbe(ElevationProbeConfig(max_leg_s=0.5))
    t = 0.0
    while probe.stage is not ProbeStage.DONE and t < 10.0:
        probe.step(t, 0.0, 1e-4)  # the probe never moves
        t += 1.0 / 30.0
    assert probe.stage is ProbeStage.DONE and t < 3.0
