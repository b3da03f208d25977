"""The tissue contact law: force-indentation curve, face-on-sphere geometry, damping, friction."""
import numpy as np
import pytest

from us_sim_bridge.contact_model import (ContactParams, contact_force, face_sphere_contact,
                                         indentation_for_force, static_normal_force)
from us_sim_bridge.phantom import probe_pose_on_sphere

R = 0.076
HALF_W, HALF_T = 0.025, 0.011


def test_static_force_grows_smoothly_with_indentation():
    d = np.linspace(0.0, 6e-3, 601)
    f = static_normal_force(d)
    assert f[0] == 0.0
    assert np.all(np.diff(f) > 0)  # strictly monotonic
    slope = np.diff(f) / np.diff(d)
    assert np.all(np.diff(slope) > 0)  # stiffening, no kink
    assert slope[0] < 100.0  # starts soft: no force jump at first touch (N/m)
    # "a few N per mm" in the working range 2-5 mm
    k_mm = slope[(d[:-1] >= 2e-3) & (d[:-1] <= 5e-3)] * 1e-3
    assert 1.5 < k_mm.min() and k_mm.max() < 4.0
    assert static_normal_force(-1e-3) == 0.0


def test_indentation_for_force_inverts_the_curve():
    for force in (0.5, 2.0, 5.0, 10.0):
        assert static_normal_force(indentation_for_force(force)) == pytest.approx(force, rel=1e-12)
    with pytest.raises(ValueError):
        indentation_for_force(-1.0)


def test_flat_face_on_sphere_indentation_is_the_pressed_depth():
    for depth in (-2e-3, 0.5e-3, 3e-3):
        pose = probe_pose_on_sphere(R - depth, 0.4, 1.0, 0.3)
        contact = face_sphere_contact(pose.position, pose.rotation, HALF_W, HALF_T, R)
        assert contact.indentation_m == pytest.approx(depth, abs=1e-12)
        np.testing.assert_allclose(contact.normal, -pose.rotation[:, 2], atol=1e-12)
        np.testing.assert_allclose(contact.point, pose.position, atol=1e-12)


def test_tilted_face_touches_at_its_edge():
    pose = probe_pose_on_sphere(R + 1e-3, 0.3, 0.0, 0.0)  # 1 mm above the surface
    tilt = np.radians(20.0)
    rot_y = np.array([[np.cos(tilt), 0, np.sin(tilt)], [0, 1, 0], [-np.sin(tilt), 0, np.cos(tilt)]])
    rot = pose.rotation @ rot_y
    contact = face_sphere_contact(pose.position, rot, HALF_W, HALF_T, R)
    lateral = (contact.point - pose.position) @ rot[:, 0]
    assert abs(lateral) == pytest.approx(HALF_W)  # the closest point is on the edge
    assert contact.in_contact  # the edge dips into the tissue although the centre is above it


def test_face_below_the_table_is_not_in_tissue():
    pose = probe_pose_on_sphere(R - 2e-3, np.radians(100.0), 0.0, 0.0)
    contact = face_sphere_contact(pose.position, pose.rotation, HALF_W, HALF_T, R)
    assert not contact.in_contact


def test_damping_and_friction():
    params = ContactParams()
    pose = probe_pose_on_sphere(R - 3e-3, 0.0, 0.0, 0.0)
    contact = face_sphere_contact(pose.position, pose.rotation, HALF_W, HALF_T, R)
    n = contact.normal
    static = contact_force(contact, np.zeros(3), params)
    np.testing.assert_allclose(static, static_normal_force(3e-3) * n, rtol=1e-12)
    pressing = contact_force(contact, -0.01 * n, params)
    releasing = contact_force(contact, 0.01 * n, params)
    assert pressing @ n > static @ n > releasing @ n > 0.0
    slide = np.cross(n, [1.0, 0.0, 0.0])
    sliding = contact_force(contact, 0.05 * slide, params)
    tangential = sliding - (sliding @ n) * n
    assert tangential @ slide < 0.0  # friction opposes the slip
    assert np.linalg.norm(tangential) <= params.friction_coefficient * (sliding @ n) + 1e-12
    lifted = face_sphere_contact(pose.position + 5e-3 * n, pose.rotation, HALF_W, HALF_T, R)
    np.testing.assert_array_equal(contact_force(lifted, np.zeros(3), params), np.zeros(3))
