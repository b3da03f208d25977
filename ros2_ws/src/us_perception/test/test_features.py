"""Mask features (largest component, area, probe-frame centroid) and the confidence moment."""

import numpy as np
import pytest

from us_perception import MaskFeatures, confidence_moment, mask_features
from us_perception.features import FEATURE_ORDER, largest_component


def test_rectangle_area_and_centroid_in_the_probe_frame() -> None:
    mask = np.zeros((100, 80), dtype=bool)
    mask[10:30, 50:60] = True  # rows 10..29, cols 50..59
    f = mask_features(mask, (0.0005, 0.0002))
    assert f.visible
    assert f.area_m2 == pytest.approx(200 * 0.0005 * 0.0002)
    assert f.centroid_depth_m == pytest.approx((19.5 + 0.5) * 0.0005)  # pixel centres
    assert f.centroid_lateral_m == pytest.approx((54.5 + 0.5 - 40) * 0.0002)  # right of centre: > 0
    assert f.as_array().tolist() == pytest.approx([f.area_m2, f.centroid_lateral_m, f.centroid_depth_m, 1.0])


def test_centred_blob_has_zero_lateral_and_scalar_spacing_is_isotropic() -> None:
    mask = np.zeros((9, 10), dtype=np.uint8)
    mask[0:3, 4:6] = 255
    f = mask_features(mask, 0.001)
    assert f.centroid_lateral_m == pytest.approx(0.0, abs=1e-15)
    assert f.centroid_depth_m == pytest.approx(0.0015)
    assert f.area_m2 == pytest.approx(6e-6)


def test_left_of_centre_is_negative() -> None:
    mask = np.zeros((4, 4), dtype=bool)
    mask[1, 0] = True
    assert mask_features(mask, 1.0).centroid_lateral_m == pytest.approx(-1.5)


def test_only_the_largest_8_connected_component_counts() -> None:
    mask = np.zeros((20, 20), dtype=bool)
    mask[2:5, 2:5] = True  # 9 px
    # A diagonal chain of 12 px: one component with 8-connectivity (12 separate ones with 4).
    for k in range(12):
        mask[6 + k, 6 + k] = True
    comp = largest_component(mask)
    assert comp.sum() == 12 and comp[6, 6] and not comp[2, 2]
    f = mask_features(mask, 1.0)
    assert f.area_m2 == pytest.approx(12.0)
    assert f.centroid_depth_m == pytest.approx(6 + 5.5 + 0.5)


def test_tie_between_components_is_deterministic() -> None:
    mask = np.zeros((5, 9), dtype=bool)
    mask[1:3, 0:2] = True
    mask[1:3, 6:8] = True
    assert mask_features(mask, 1.0).centroid_lateral_m == pytest.approx(1.0 - 4.5)


@pytest.mark.parametrize("empty", [np.zeros((16, 16), bool), np.zeros((16, 16), np.uint8), np.zeros((16, 16))])
def test_empty_mask_is_invisible_with_defined_values(empty: np.ndarray) -> None:
    f = mask_features(empty, 0.001)
    assert f == MaskFeatures(0.0, 0.0, 0.0, False)
    arr = f.as_array()
    assert np.all(np.isfinite(arr)) and arr.tolist() == [0.0, 0.0, 0.0, 0.0]
    assert len(arr) == len(FEATURE_ORDER)


def test_features_are_frozen() -> None:
    f = mask_features(np.ones((3, 3)), 1.0)
    with pytest.raises(AttributeError):
        f.area_m2 = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("spacing", [0.0, -1.0, (1.0, 0.0), (1.0, 2.0, 3.0), float("nan"), (1.0, float("inf"))])
def test_bad_spacing_raises(spacing: object) -> None:
    with pytest.raises(ValueError):
        mask_features(np.ones((3, 3)), spacing)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [np.ones((3, 3, 2)), np.ones(4), np.array([[np.nan, 1.0]]), np.array([["x"]])])
def test_bad_masks_raise(bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        mask_features(bad, 1.0)


def test_confidence_moment_index_convention() -> None:
    conf = np.zeros((4, 5))
    conf[2, 3] = 0.5  # row (depth) 2, column 3
    m = confidence_moment(conf)
    assert m.moment == pytest.approx(2 * 3 * 0.5)
    assert m.moment_normalised == pytest.approx((2 / 3) * (3 / 4) * 0.5 / 20)
    assert m.mean_confidence == pytest.approx(0.5 / 20)
    assert m.as_array().tolist() == pytest.approx([m.moment, m.moment_normalised, m.mean_confidence])
    # Transposing swaps the roles of i and j, which leaves i * j unchanged.
    assert confidence_moment(conf.T).moment == pytest.approx(m.moment)


def test_normalised_moment_does_not_depend_on_resolution() -> None:
    def scene(h: int, w: int) -> np.ndarray:
        y, x = np.mgrid[0:h, 0:w]
        return np.exp(-3.0 * y / (h - 1)) * (0.5 + 0.5 * np.cos(np.pi * x / (w - 1)))

    small, large = confidence_moment(scene(64, 48)), confidence_moment(scene(256, 192))
    assert large.moment > 100 * small.moment  # the raw moment scales with H^2 W^2
    assert large.moment_normalised == pytest.approx(small.moment_normalised, rel=0.03)
    assert large.mean_confidence == pytest.approx(small.mean_confidence, rel=0.03)
    assert confidence_moment(np.ones((7, 9))).moment_normalised == pytest.approx(0.25)


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.zeros(5), np.array([[np.inf]])])
def test_bad_confidence_maps_raise(bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        confidence_moment(bad)



def test_the_package_exports_the_confidence_moment_function_after_its_submodule_was_imported():
    """In a fresh interpreter (this one may have bound the name already): the submodule imported first."""
    import subprocess
    import sys

    code = ("import us_perception.confidence_moment; from us_perception import confidence_moment; "
            "import sys; sys.exit(0 if callable(confidence_moment) else 1)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0
