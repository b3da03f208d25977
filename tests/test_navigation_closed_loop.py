"""The navigation cores in the ROS-free closed loop (simulator + admittance controller + perception).

Models: both fitted on 25 kinematic-expert demonstrations (side-canonical, the us_demonstrations
columns); placements from another seed. Perception: the geometric (perfect) features and the
coupling-based confidence map of `usscan.scan.closed_loop`.
"""
from __future__ import annotations

import numpy as np
import pytest

from us_sim_bridge.scenario import generate_scenarios
from usscan.scan.closed_loop import ClosedLoop, GelGap, expert_training_set, fit_models, make_navigator, mirrored

pytestmark = pytest.mark.slow
PLACEMENTS = generate_scenarios(8, seed=5000)


@pytest.fixture(scope="module")
def models():
    arrays, durations = expert_training_set(generate_scenarios(25, seed=1000), seed=2000)
    return fit_models(arrays, durations)


@pytest.fixture(scope="module")
def loop():
    with ClosedLoop() as harness:
        yield harness


def true_side(scenario) -> int:
    """+1 when the seroma centre lies on the start probe's +y side of the image plane."""
    phantom = scenario.phantom()
    start = phantom.probe_pose(scenario.probe_start.polar_rad, scenario.probe_start.azimuth_rad,
                               scenario.probe_start.roll_rad)
    return int(np.sign(start.inverse_transform_point(np.asarray(scenario.seroma_center_m))[1]))


def test_the_mirrored_pair_gives_the_same_images_and_opposite_sides():
    scenario = PLACEMENTS[1]
    twin = mirrored(scenario)
    assert true_side(scenario) == -true_side(twin)
    for s in (scenario, twin):
        phantom = s.phantom()
        start = phantom.probe_pose(s.probe_start.polar_rad, s.probe_start.azimuth_rad, s.probe_start.roll_rad)
        np.testing.assert_allclose(phantom.section(start).as_array(), scenario.phantom().section(start).as_array(),
                                   atol=1e-12)


@pytest.mark.parametrize("method", ["iprompt", "interval"])
def test_both_sides_of_a_mirrored_pair_end_centred(models, loop, method):
    scenario = PLACEMENTS[1]
    for s in (scenario, mirrored(scenario)):
        trial = loop.run(s, make_navigator(method, models), method)
        assert trial.side == true_side(s), s.name  # the exploratory excursion found the side
        assert trial.success, trial.summary()
        assert not trial.force_limit_hit


@pytest.mark.parametrize("index", range(4))
def test_the_exploration_finds_the_side_on_both_of_each_pair(models, loop, index):
    scenario = PLACEMENTS[index]
    for s in (scenario, mirrored(scenario)):
        navigator = make_navigator("iprompt", models)
        trial = loop.run(s, navigator, "iprompt")
        assert trial.side == true_side(s), (s.name, trial.summary())


def test_a_scan_passes_a_poor_image_stretch_and_still_succeeds(models, loop):
    gap = GelGap(start_s=1.0, end_s=2.5, side=-1, fraction=0.6)
    trial = loop.run(PLACEMENTS[0], make_navigator("servo", models), "servo", gaps=(gap,))
    assert trial.success, trial.summary()
    t = trial.record["t"]
    stages = trial.record["stage"]
    during = (t > gap.start_s + 0.2) & (t < gap.end_s)
    assert all(stage == "restoring contact" for stage in stages[during])
    targets = trial.record["target"][during]
    assert np.linalg.norm(targets[-1] - targets[0]) < 1e-3  # held (the tilt turns about the face centre)
    assert any(stage != "restoring contact" for stage in stages[t > gap.end_s + 0.2])


def test_the_harness_trains_on_the_us_demonstrations_columns():
    from us_demonstrations.dataset import DIM_NAMES, OBSERVED_DIMS
    from us_promp_core.navigation import FEATURE_NAMES, MOTION_NAMES
    from usscan.scan import closed_loop

    assert closed_loop.DIM_NAMES == DIM_NAMES and closed_loop.OBSERVED_DIMS == OBSERVED_DIMS
    assert tuple(DIM_NAMES[i] for i in OBSERVED_DIMS) == FEATURE_NAMES
    assert set(MOTION_NAMES) <= set(DIM_NAMES)
