"""Scripted expert: demonstrations start at the scenario start, end centred, vary human-like."""
import dataclasses
import math

import numpy as np
import pytest

from us_sim_bridge.expert import ExpertStyle, demonstrate, demonstrate_scenarios, expert_path
from us_sim_bridge.phantom import probe_pose_on_sphere
from us_sim_bridge.scenario import generate_scenarios

SCENARIOS = generate_scenarios(12, seed=11)


@pytest.fixture(scope="module")
def demos():
    return demonstrate_scenarios(SCENARIOS, seed=5)


def test_demo_starts_at_the_scenario_start(demos):
    for scenario, demo in zip(SCENARIOS, demos):
        phantom, start = scenario.phantom(), scenario.probe_start
        pose = phantom.probe_pose_world(start.polar_rad, start.azimuth_rad, start.roll_rad)
        np.testing.assert_allclose(demo.probe_positions_world_m[0], pose.position, atol=1e-12)
        np.testing.assert_allclose(demo.probe_rotations_world[0], pose.rotation, atol=1e-12)
        np.testing.assert_allclose(demo.motion[0], np.zeros(6), atol=1e-12)
        assert demo.features[0, 3] == 1.0
        assert demo.features[0, 0] < 0.6 * math.pi * scenario.seroma_radius_m**2


def test_demo_ends_with_the_seroma_centred(demos):
    for scenario, demo in zip(SCENARIOS, demos):
        area, lateral, _, visible = demo.features[-1]
        assert visible == 1.0
        assert abs(lateral) < 1e-3, scenario.name
        assert area == pytest.approx(math.pi * scenario.seroma_radius_m**2, rel=0.01)
        goal = scenario.phantom().centred_probe_angles()
        np.testing.assert_allclose(demo.angles_rad[-1, :2], goal, atol=1e-9)


def test_probe_stays_on_the_surface_beam_inward(demos):
    for scenario, demo in zip(SCENARIOS, demos):
        p, r = demo.probe_positions_phantom_m, demo.probe_rotations_phantom
        np.testing.assert_allclose(np.linalg.norm(p, axis=1), scenario.breast_radius_m, rtol=1e-12)
        np.testing.assert_allclose(r[:, :, 2], -p / scenario.breast_radius_m, atol=1e-12)


def test_angles_reproduce_the_poses(demos):
    demo = demos[0]
    radius = SCENARIOS[0].breast_radius_m
    for angles, position, rotation in zip(demo.angles_rad, demo.probe_positions_phantom_m, demo.probe_rotations_phantom):
        pose = probe_pose_on_sphere(radius, *angles)
        np.testing.assert_allclose(pose.position, position, atol=1e-12)
        np.testing.assert_allclose(pose.rotation, rotation, atol=1e-9)
    # the path is a function of time: between samples too (the clinician node follows it)
    times = np.linspace(0.0, demo.duration_s, 7)[1:-1] + 0.011
    for pose, angles in zip(demo.path.poses(times), demo.path.angles(times)):
        expected = probe_pose_on_sphere(radius, *angles)
        np.testing.assert_allclose(pose.position, expected.position, atol=1e-12)
        np.testing.assert_allclose(pose.rotation, expected.rotation, atol=1e-9)


def test_sampled_at_the_image_rate_for_a_human_duration(demos):
    for demo in demos:
        np.testing.assert_allclose(np.diff(demo.times_s), 1.0 / 30.0, rtol=1e-9)
        assert 4.0 - 1 / 30 <= demo.duration_s <= 9.0 + 1 / 30
        assert demo.features.shape == (len(demo.times_s), 4)
        assert demo.motion.shape == (len(demo.times_s), 6)


def test_motion_is_the_pose_relative_to_start_in_the_start_frame(demos):
    demo = demos[3]
    r0, p0 = demo.probe_rotations_world[0], demo.probe_positions_world_m[0]
    np.testing.assert_allclose(demo.motion[-1, :3], r0.T @ (demo.probe_positions_world_m[-1] - p0), atol=1e-12)
    # the probe turns with the surface normal: turn angle = arc angle between start and end
    n0, n1 = -demo.probe_rotations_phantom[0][:, 2], -demo.probe_rotations_phantom[-1][:, 2]
    arc = math.acos(np.clip(n0 @ n1, -1, 1))
    assert np.linalg.norm(demo.motion[-1, 3:]) == pytest.approx(arc, abs=math.radians(8.0))


def test_motion_and_features_do_not_depend_on_the_world_placement():
    scenario = SCENARIOS[2]
    moved = dataclasses.replace(scenario, breast_center_xy_m=(-0.05, 0.07), breast_yaw_rad=scenario.breast_yaw_rad + 1.0)
    a = demonstrate_scenarios([scenario], seed=9)[0]
    b = demonstrate_scenarios([moved], seed=9)[0]
    np.testing.assert_allclose(a.motion, b.motion, atol=1e-12)
    np.testing.assert_allclose(a.features, b.features, atol=1e-12)
    assert np.linalg.norm(a.probe_positions_world_m[0] - b.probe_positions_world_m[0]) > 0.01


def test_deterministic_per_seed_and_varied_across_seeds(demos):
    again = demonstrate_scenarios(SCENARIOS, seed=5)
    for a, b in zip(demos, again):
        np.testing.assert_array_equal(a.times_s, b.times_s)
        np.testing.assert_array_equal(a.motion, b.motion)
        np.testing.assert_array_equal(a.features, b.features)
    other = demonstrate_scenarios(SCENARIOS, seed=6)
    assert all(a.duration_s != b.duration_s for a, b in zip(demos, other))
    durations = [d.duration_s for d in demos]
    assert np.std(durations) > 0.5


def test_path_follows_the_great_circle_with_small_wobble(demos):
    for scenario, demo in zip(SCENARIOS, demos):
        path = demo.path
        across = np.abs(demo.probe_positions_phantom_m @ path.arc_axis)  # distance from the arc's plane
        assert across.max() < 1.0e-3, scenario.name
        assert across.max() > 1e-6, scenario.name  # there is some wobble


def test_starts_and_ends_at_rest(demos):
    for demo in demos:
        steps = np.linalg.norm(np.diff(demo.probe_positions_phantom_m, axis=0), axis=1)
        assert steps[0] < 0.05 * steps.max()
        assert steps[-1] < 0.05 * steps.max()


def test_speed_profile_varies_between_demos(demos):
    peaks = []
    for demo in demos:
        steps = np.linalg.norm(np.diff(demo.probe_positions_phantom_m, axis=0), axis=1)
        distance = np.concatenate([[0.0], np.cumsum(steps)])
        peaks.append(np.interp(0.5 * distance[-1], distance, demo.times_s) / demo.duration_s)
    assert np.std(peaks) > 0.02  # half the path is reached at different phases


def test_overshoot_passes_the_goal_and_comes_back():
    scenario = SCENARIOS[0]
    style = ExpertStyle(overshoot_probability=1.0, overshoot_fraction=(0.1, 0.1), hesitation_probability=0.0)
    path = expert_path(scenario.phantom(), scenario.probe_start, np.random.default_rng(1), style)
    assert path.progress.max() > 1.05
    assert path.progress[-1] == pytest.approx(1.0)
    demo = demonstrate(scenario.phantom(), scenario.probe_start, np.random.default_rng(1), style)
    assert abs(demo.features[-1, 1]) < 1e-3


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="duration_s"):
        ExpertStyle(duration_s=(5.0, 4.0))
    with pytest.raises(ValueError, match="rate_hz"):
        ExpertStyle(rate_hz=0.0)
    with pytest.raises(ValueError, match="peak_speed_phase"):
        ExpertStyle(peak_speed_phase=(0.1, 0.5))
    scenario = SCENARIOS[0]
    path = expert_path(scenario.phantom(), scenario.probe_start, np.random.default_rng(0))
    with pytest.raises(ValueError, match="times"):
        path.rotations(path.duration_s + 1.0)
    with pytest.raises(ValueError, match="times"):
        path.angles(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="no scenarios"):
        demonstrate_scenarios([], seed=0)


def test_mirrored_seroma_gives_the_same_images_and_the_opposite_elevation_motion():
    """Reflecting the seroma through the start image plane changes no image feature but flips the
    elevation component of the motion: the features cannot tell which way to go in elevation."""
    style = ExpertStyle(wobble_rms_m=(0.0, 0.0), roll_drift_sd_rad=0.0, roll_wobble_rms_rad=0.0)
    for scenario in SCENARIOS:
        phantom, start = scenario.phantom(), scenario.probe_start
        elevation = phantom.probe_pose(start.polar_rad, start.azimuth_rad, start.roll_rad).rotation[:, 1]
        mirrored_center = phantom.seroma_center - 2.0 * (phantom.seroma_center @ elevation) * elevation
        if mirrored_center[2] - phantom.seroma_radius_m <= 0.0:
            continue  # the mirror image would reach below the breast base
        mirrored = dataclasses.replace(phantom, seroma_center=mirrored_center)
        a = demonstrate(phantom, start, np.random.default_rng(4), style)
        b = demonstrate(mirrored, start, np.random.default_rng(4), style)
        np.testing.assert_allclose(b.features, a.features, atol=1e-9)
        np.testing.assert_allclose(b.motion[:, [0, 2]], a.motion[:, [0, 2]], atol=1e-9)
        np.testing.assert_allclose(b.motion[:, 1], -a.motion[:, 1], atol=1e-9)
        assert np.abs(a.motion[-1, 1]) > 1e-3  # a real elevation move, now in the other direction
        return
    pytest.fail("no scenario whose mirror image fits in the breast")
