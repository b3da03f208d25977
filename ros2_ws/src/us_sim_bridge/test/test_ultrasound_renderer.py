"""The B-mode renderer: ground truth, anechoic seroma, coupling, interfaces, tissue-anchored speckle."""
import cv2
import numpy as np
import pytest

from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.phantom import Phantom, Pose
from us_sim_bridge.scenario import generate_scenarios
from us_sim_bridge.ultrasound_renderer import RenderParams, UltrasoundRenderer, column_indentation, render

PLANE = ImagePlane()


@pytest.fixture(scope="module")
def renderer() -> UltrasoundRenderer:
    return UltrasoundRenderer(RenderParams(), PLANE, tissue_seed=5)


@pytest.fixture(scope="module")
def scenarios():
    return generate_scenarios(12, 21)


def _centred(phantom: Phantom, roll: float = 0.3, indentation: float = 3e-3) -> Pose:
    polar, azimuth = phantom.centred_probe_angles()
    return phantom.probe_pose(polar, azimuth, roll, indentation)


def _tilted(pose: Pose, angle_rad: float) -> Pose:
    """The pose turned about its elevation axis (y) through the face centre: one end lifts."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return Pose(pose.position, pose.rotation @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]))


def test_same_input_same_frame(renderer, scenarios):
    phantom = scenarios[0].phantom()
    pose = _centred(phantom)
    a = renderer.render(phantom, pose, np.random.default_rng(4))
    b = UltrasoundRenderer(RenderParams(), PLANE, tissue_seed=5).render(phantom, pose, np.random.default_rng(4))
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.image.dtype == np.uint8 and a.image.shape == (PLANE.height_px, PLANE.width_px)
    assert a.mask.dtype == bool
    other = renderer.render(phantom, pose, np.random.default_rng(5)).image
    assert not np.array_equal(a.image, other)  # the electronic noise is drawn per frame
    image, mask = render(phantom, pose, np.random.default_rng(4), tissue_seed=5)  # standalone form
    np.testing.assert_array_equal(image, a.image)
    np.testing.assert_array_equal(mask, a.mask)


def test_ground_truth_matches_the_phantom_geometry(renderer, scenarios):
    for scenario in scenarios[:6]:
        phantom = scenario.phantom()
        pose = _centred(phantom)
        frame = renderer.render(phantom, pose)
        np.testing.assert_allclose(frame.seroma_center_probe, pose.inverse_transform_point(phantom.seroma_center))
        section = phantom.section(pose, PLANE)
        area = frame.mask.sum() * PLANE.row_spacing_m * PLANE.col_spacing_m
        assert area == pytest.approx(section.area_m2, rel=0.03)
        rows, cols = np.nonzero(frame.mask)
        assert PLANE.lateral_centres_m()[cols].mean() == pytest.approx(section.centroid_lateral_m, abs=2e-4)
        assert PLANE.depth_centres_m()[rows].mean() == pytest.approx(section.centroid_depth_m, abs=2e-4)


def test_dark_region_matches_the_mask(renderer, scenarios):
    """Clean conditions (full contact, default noise): a median filter and a threshold at half the
    tissue level find the anechoic seroma with IoU >= 0.9."""
    for scenario in scenarios:
        phantom = scenario.phantom()
        frame = renderer.render(phantom, _centred(phantom), np.random.default_rng(1))
        in_view = PLANE.depth_centres_m()[:, None] < frame.tissue_depth_m[None, :]
        region = (frame.coupling > 0.99)[None, :] & in_view
        smooth = cv2.medianBlur(frame.image, 5).astype(float)
        dark = (smooth < 0.5 * np.median(smooth[region])) & region
        truth = frame.mask & region
        iou = (dark & truth).sum() / (dark | truth).sum()
        assert iou >= 0.9, f"{scenario.name}: IoU {iou:.3f}"


def test_posterior_enhancement_and_anechoic_inside(renderer, scenarios):
    phantom = scenarios[1].phantom()
    frame = renderer.render(phantom, _centred(phantom), np.random.default_rng(2))
    img = frame.image.astype(float)
    rows, cols = np.nonzero(frame.mask)
    core = cv2.erode(frame.mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    tissue_level = np.median(img[:rows.min(), :])
    assert core.sum() > 500 and np.mean(img[core]) < 0.1 * tissue_level
    below = slice(rows.max() + 10, min(rows.max() + 60, PLANE.height_px))
    centre = slice(int(np.percentile(cols, 30)), int(np.percentile(cols, 70)))
    beside = np.r_[0:max(cols.min() - 10, 1), min(cols.max() + 10, PLANE.width_px - 1):PLANE.width_px]
    assert np.mean(img[below, centre]) > np.mean(img[below][:, beside]) + 10


def test_lifted_probe_gives_a_dark_image(renderer, scenarios):
    phantom = scenarios[2].phantom()
    frame = renderer.render(phantom, _centred(phantom, indentation=-3e-3), np.random.default_rng(3))
    assert np.all(frame.coupling == 0.0)
    assert not frame.mask.any()
    skip = int(np.ceil(PLANE.height_px * 2e-3 / PLANE.depth_m))  # the lens ring-down in the first 2 mm
    assert frame.image[skip:].mean() < 3.0
    assert frame.image.max() < 128


def test_tilted_probe_gives_a_partly_dark_image(renderer, scenarios):
    phantom = scenarios[3].phantom()
    pose = _tilted(_centred(phantom, indentation=1.5e-3), np.radians(8.0))
    frame = renderer.render(phantom, pose, np.random.default_rng(3))
    indentation = column_indentation(phantom, pose, PLANE)
    lifted = indentation < -1e-3
    pressed = indentation > 1e-3
    assert lifted.sum() > 40 and pressed.sum() > 40  # one end up, the other pressed in
    assert frame.image[20:, lifted].mean() < 3.0
    assert frame.image[20:, pressed].mean() > 40.0
    assert not frame.mask[:, lifted].any()


def test_coupling_override_darkens_columns(renderer, scenarios):
    phantom = scenarios[4].phantom()
    pose = _centred(phantom)
    coupling = np.ones(PLANE.width_px)
    coupling[:64] = 0.0  # a gel gap at one edge
    frame = renderer.render(phantom, pose, None, coupling)
    assert frame.image[20:, :64].mean() < 3.0 and frame.image[20:, 64:].mean() > 40.0
    with pytest.raises(ValueError):
        renderer.render(phantom, pose, None, np.ones(10))


def test_bottom_interface_reflects_and_shadows():
    """A small breast: the beam reaches the table inside the field of view."""
    phantom = Phantom(np.array([0.5, 0.0, 0.0]), 0.0, 0.040, np.array([0.0, 0.0, 0.02]), 0.006)
    pose = phantom.probe_pose(0.5, 0.5, 0.0, 2e-3)  # beam misses the seroma
    frame = UltrasoundRenderer(RenderParams(), PLANE, 1).render(phantom, pose)
    centre = slice(PLANE.width_px // 2 - 10, PLANE.width_px // 2 + 10)
    bottom_row = int(np.median(frame.tissue_depth_m[centre]) / PLANE.row_spacing_m)
    assert abs(np.median(frame.tissue_depth_m[centre]) - (0.040 - 2e-3)) < 1e-3
    profile = frame.image[:, centre].astype(float).mean(axis=1)
    assert profile[bottom_row - 2:bottom_row + 3].max() > profile[bottom_row - 30:bottom_row - 10].mean() + 30
    tissue = profile[bottom_row - 60:bottom_row - 10].mean()
    assert profile[bottom_row + 10:].mean() < 0.25 * tissue  # acoustic shadow beyond the table


def _speckle(image: np.ndarray) -> np.ndarray:
    """The speckle alone: the image minus its local mean."""
    img = image.astype(np.float32)
    return img - cv2.blur(img, (15, 15))


def test_speckle_is_anchored_to_the_tissue(renderer, scenarios):
    """Moving the probe by whole pixels along the array shifts the speckle with it; moving it out
    of the plane by 1 mm decorrelates it."""
    phantom = scenarios[5].phantom()
    polar, azimuth = phantom.centred_probe_angles()
    pose = phantom.probe_pose(polar + 0.5, azimuth, np.pi / 2, 4e-3)  # plane away from the seroma
    assert not renderer.render(phantom, pose).mask.any()
    k = 20
    shifted = Pose(pose.position + k * PLANE.col_spacing_m * pose.rotation[:, 0], pose.rotation)
    out_of_plane = Pose(pose.position + 1e-3 * pose.rotation[:, 1], pose.rotation)
    a = _speckle(renderer.render(phantom, pose).image)
    b = _speckle(renderer.render(phantom, shifted).image)
    c = _speckle(renderer.render(phantom, out_of_plane).image)
    rows = slice(20, 200)
    same = np.corrcoef(a[rows, k + 40:200].ravel(), b[rows, 40:200 - k].ravel())[0, 1]
    moved = np.corrcoef(a[rows, 40:200].ravel(), c[rows, 40:200].ravel())[0, 1]
    assert same > 0.95
    assert abs(moved) < 0.2
