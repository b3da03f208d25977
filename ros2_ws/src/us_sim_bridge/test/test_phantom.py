"""Phantom geometry: probe frames on the sphere, seroma section features, scenario starts."""
import math

import numpy as np
import pytest

from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.phantom import Phantom, Pose, probe_pose_on_sphere, rot_z, section_of_sphere, spherical_direction
from us_sim_bridge.scenario import generate_scenarios, is_partly_visible

PLANE = ImagePlane()


def monte_carlo_section(center_in_probe, radius_m, plane, samples=400_000, seed=0):
    """Area (m^2) and centroid (lateral, depth) of sphere ∩ image rectangle by uniform sampling."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-plane.aperture_m / 2, plane.aperture_m / 2, samples)
    z = rng.uniform(0.0, plane.depth_m, samples)
    cx, cy, cz = center_in_probe
    inside = (x - cx) ** 2 + cy**2 + (z - cz) ** 2 <= radius_m**2
    area = inside.mean() * plane.aperture_m * plane.depth_m
    return area, x[inside].mean(), z[inside].mean()


@pytest.mark.parametrize("center, radius", [
    ((0.0, 0.0, 0.025), 0.012),       # whole circle in view
    ((0.004, 0.007, 0.030), 0.010),   # elevation offset: smaller circle, off-centre
    ((-0.017, 0.002, 0.020), 0.012),  # clipped at the lateral edge of the aperture
    ((0.015, -0.004, 0.006), 0.010),  # clipped at the edge and at the probe face (depth 0)
    ((0.0, 0.001, 0.050), 0.012),     # clipped at the bottom of the view
])
def test_section_matches_monte_carlo(center, radius):
    section = section_of_sphere(np.array(center), radius, PLANE)
    area, lateral, depth = monte_carlo_section(center, radius, PLANE)
    assert section.visible
    assert section.area_m2 == pytest.approx(area, rel=0.02)
    assert section.centroid_lateral_m == pytest.approx(lateral, abs=1e-4)
    assert section.centroid_depth_m == pytest.approx(depth, abs=1e-4)
    assert section.full_area_m2 == pytest.approx(math.pi * (radius**2 - center[1] ** 2), rel=1e-9)


@pytest.mark.parametrize("center", [(0.0, 0.013, 0.025), (0.035, 0.0, 0.025)])
def test_section_not_visible_when_plane_or_view_misses(center):
    section = section_of_sphere(np.array(center), 0.012, PLANE)
    assert not section.visible
    assert section.area_m2 == 0.0
    assert section.as_array()[3] == 0.0


@pytest.mark.parametrize("polar, azimuth, roll", [(0.3, 1.1, 0.0), (1.0, -2.5, 0.7), (0.05, 0.2, -1.4)])
def test_probe_pose_on_sphere_frame(polar, azimuth, roll):
    radius = 0.076
    pose = probe_pose_on_sphere(radius, polar, azimuth, roll)
    r = pose.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pose.position), radius, rtol=1e-12)
    # beam (probe z) along the inward normal: from the face towards the sphere centre
    np.testing.assert_allclose(r[:, 2], -pose.position / radius, atol=1e-12)
    # y = z x x (the probe frame is right-handed with the documented axis order)
    np.testing.assert_allclose(r[:, 1], np.cross(r[:, 2], r[:, 0]), atol=1e-12)


def test_roll_zero_lateral_axis_points_along_meridian_to_larger_polar():
    polar, azimuth, step = 0.4, 0.8, 1e-6
    pose = probe_pose_on_sphere(0.076, polar, azimuth, 0.0)
    moved = probe_pose_on_sphere(0.076, polar + step, azimuth, 0.0)
    direction = (moved.position - pose.position) / np.linalg.norm(moved.position - pose.position)
    np.testing.assert_allclose(pose.rotation[:, 0], direction, atol=1e-5)


def test_positive_roll_turns_lateral_axis_right_handed_about_beam():
    base = probe_pose_on_sphere(0.076, 0.5, -0.3, 0.0)
    rolled = probe_pose_on_sphere(0.076, 0.5, -0.3, 0.6)
    np.testing.assert_allclose(rolled.rotation, base.rotation @ rot_z(0.6), atol=1e-12)
    np.testing.assert_allclose(rolled.position, base.position, atol=1e-15)


def test_centred_pose_shows_full_section_at_lateral_zero():
    center = 0.040 * spherical_direction(0.5, 2.0)
    phantom = Phantom(np.array([0.5, 0.1, 0.0]), 0.7, 0.076, center, 0.011)
    polar, azimuth = phantom.centred_probe_angles()
    for roll in (0.0, 1.0, -2.0):
        section = phantom.section(phantom.probe_pose(polar, azimuth, roll))
        assert section.visible
        assert abs(section.centroid_lateral_m) < 1e-6
        assert section.area_m2 == pytest.approx(math.pi * 0.011**2, rel=2e-3)
        assert section.centroid_depth_m == pytest.approx(0.076 - 0.040, abs=1e-6)


def test_world_pose_composes_yaw_and_base():
    phantom = Phantom(np.array([0.45, -0.05, 0.0]), 0.9, 0.076, np.array([0.01, 0.0, 0.04]), 0.01)
    local = phantom.probe_pose(0.3, 0.2, 0.1)
    world = phantom.probe_pose_world(0.3, 0.2, 0.1)
    np.testing.assert_allclose(world.position, rot_z(0.9) @ local.position + phantom.base_center_world, atol=1e-12)
    np.testing.assert_allclose(world.rotation, rot_z(0.9) @ local.rotation, atol=1e-12)
    back = world.compose(world.inverse())
    np.testing.assert_allclose(back.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(back.position, np.zeros(3), atol=1e-12)
    assert isinstance(back, Pose)


def test_phantom_rejects_a_seroma_outside_the_breast():
    with pytest.raises(ValueError, match="does not fit"):
        Phantom(np.zeros(3), 0.0, 0.076, np.array([0.0, 0.0, 0.07]), 0.012)
    with pytest.raises(ValueError, match="below the breast base"):
        Phantom(np.zeros(3), 0.0, 0.076, np.array([0.0, 0.03, 0.005]), 0.010)


def test_generated_starts_show_the_seroma_partly():
    scenarios = generate_scenarios(40, seed=7)
    for s in scenarios:
        phantom = s.phantom()
        start = s.probe_start
        section = phantom.section(phantom.probe_pose(start.polar_rad, start.azimuth_rad, start.roll_rad))
        assert section.visible, s.name
        assert 0.0 < section.area_m2 < 0.6 * math.pi * s.seroma_radius_m**2, s.name
        assert is_partly_visible(phantom, start)


def test_scenario_generator_is_deterministic_per_seed():
    assert generate_scenarios(5, seed=3) == generate_scenarios(5, seed=3)
    assert generate_scenarios(5, seed=3) != generate_scenarios(5, seed=4)
