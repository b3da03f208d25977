"""Image plane geometry: columns = lateral (x_probe), rows = depth (z_probe) from the face, spacing, bad input."""
import dataclasses
import math

import numpy as np
import pytest

from us_common.geometry import Pose
from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.scenario import generate_scenarios
from us_sim_bridge.ultrasound_renderer import RenderParams, UltrasoundRenderer

# deliberately non-square and anisotropic, so swapped axes or spacings show
PLANE = ImagePlane(aperture_m=0.030, depth_m=0.060, width_px=60, height_px=96)


def _pixel_of(plane: ImagePlane, lateral_m: float, depth_m: float) -> tuple[float, float]:
    """(row, column) of a point of the x-z plane, inverting the module's pixel-centre formula."""
    return depth_m / plane.row_spacing_m - 0.5, lateral_m / plane.col_spacing_m + plane.width_px / 2.0 - 0.5


def test_default_field_of_view_and_spacing():
    plane = ImagePlane()
    assert (plane.aperture_m, plane.depth_m, plane.width_px, plane.height_px) == (0.040, 0.055, 256, 256)
    assert plane.col_spacing_m == pytest.approx(0.040 / 256, rel=1e-12)
    assert plane.row_spacing_m == pytest.approx(0.055 / 256, rel=1e-12)


def test_pixel_spacing_is_row_depth_then_column_lateral():
    row, col = PLANE.pixel_spacing_m
    assert row == pytest.approx(0.060 / 96, rel=1e-12) == PLANE.row_spacing_m
    assert col == pytest.approx(0.030 / 60, rel=1e-12) == PLANE.col_spacing_m
    assert row != pytest.approx(col)  # the test plane is anisotropic: order matters


def test_lateral_centres_are_symmetric_about_the_face_centre():
    x = PLANE.lateral_centres_m()
    assert x.shape == (PLANE.width_px,)
    np.testing.assert_allclose(np.diff(x), PLANE.col_spacing_m, rtol=1e-9)
    np.testing.assert_allclose(x, -x[::-1], atol=1e-15)  # column c mirrors column W-1-c
    # the pixels tile the aperture exactly: outer edges at +-aperture/2
    assert x[0] - PLANE.col_spacing_m / 2 == pytest.approx(-PLANE.aperture_m / 2, abs=1e-15)
    assert x[-1] + PLANE.col_spacing_m / 2 == pytest.approx(PLANE.aperture_m / 2, abs=1e-15)
    assert np.all(np.diff(x) > 0)  # column index grows along +x_probe


def test_odd_width_has_a_centre_column_on_the_beam_axis():
    plane = ImagePlane(aperture_m=0.027, width_px=9)
    x = plane.lateral_centres_m()
    assert x[4] == pytest.approx(0.0, abs=1e-15)
    assert x[0] == pytest.approx(-4 * 0.003, rel=1e-12)


def test_depth_centres_start_half_a_row_below_the_face():
    z = PLANE.depth_centres_m()
    assert z.shape == (PLANE.height_px,)
    assert z[0] == pytest.approx(PLANE.row_spacing_m / 2, rel=1e-12)  # row 0 touches the face
    assert z[-1] + PLANE.row_spacing_m / 2 == pytest.approx(PLANE.depth_m, rel=1e-12)
    np.testing.assert_allclose(np.diff(z), PLANE.row_spacing_m, rtol=1e-9)
    assert np.all(z > 0)  # depth runs along +z_probe, into the tissue


def test_pixel_centres_round_trip_through_the_documented_formula():
    rows, cols = np.meshgrid(np.arange(PLANE.height_px), np.arange(PLANE.width_px), indexing="ij")
    z = PLANE.depth_centres_m()[rows]
    x = PLANE.lateral_centres_m()[cols]
    r, c = _pixel_of(PLANE, x, z)
    np.testing.assert_allclose(r, rows, atol=1e-9)
    np.testing.assert_allclose(c, cols, atol=1e-9)


def test_renderer_puts_the_probe_x_axis_along_columns_and_z_along_rows():
    """A seroma seen off-centre lands at the pixel the plane geometry predicts (not transposed)."""
    phantom = generate_scenarios(1, 21)[0].phantom()
    polar, azimuth = phantom.centred_probe_angles()
    centred = phantom.probe_pose(polar, azimuth, 0.0, 3e-3)
    # slide the probe 2 mm along -x_probe: the seroma moves to +2 mm lateral in the image
    shifted = Pose(centred.position - 2e-3 * centred.rotation[:, 0], centred.rotation)
    result = UltrasoundRenderer(RenderParams(), PLANE, tissue_seed=1).render(phantom, shifted)
    assert result.image.shape == result.mask.shape == (PLANE.height_px, PLANE.width_px)
    cx, cy, cz = result.seroma_center_probe
    assert cx == pytest.approx(2e-3, abs=1e-4)
    assert abs(cy) < 1e-4  # the image is the x-z plane: the seroma is cut through its middle
    rows, cols = np.nonzero(result.mask)
    expected_row, expected_col = _pixel_of(PLANE, cx, cz)
    assert cols.mean() == pytest.approx(expected_col, abs=0.5)
    assert rows.mean() == pytest.approx(expected_row, abs=0.5)


@pytest.mark.parametrize("field, value", [
    ("aperture_m", 0.0), ("aperture_m", -0.04), ("aperture_m", math.nan), ("aperture_m", math.inf),
    ("depth_m", 0.0), ("depth_m", -1e-3), ("depth_m", math.nan),
    ("width_px", 7), ("width_px", 0), ("width_px", 100.5), ("height_px", -256), ("height_px", 7.0),
])
def test_bad_geometry_is_rejected_with_the_field_name(field, value):
    with pytest.raises(ValueError, match=f"ImagePlane.{field}"):
        ImagePlane(**{field: value})


def test_smallest_grid_is_accepted_and_the_plane_is_immutable():
    plane = ImagePlane(width_px=8, height_px=8)
    assert plane.lateral_centres_m().shape == (8,) and plane.depth_centres_m().shape == (8,)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plane.width_px = 16  # type: ignore[misc]
