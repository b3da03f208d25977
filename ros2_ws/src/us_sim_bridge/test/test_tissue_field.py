"""Tissue-anchored fields: one uniform complex scatterer per voxel, smooth unit-deviation echogenicity."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.tissue_field import TissueField

FIELD = TissueField(seed=3)
VOXEL = FIELD.voxel_m
ROT = Rotation.from_rotvec([0.4, -0.9, 0.3]).as_matrix()  # an oblique image plane in the phantom
EX, EZ = ROT[:, 0], ROT[:, 2]


def _voxel_centre(point) -> np.ndarray:
    """The centre of the voxel holding ``point`` (phantom frame, m)."""
    return (np.floor(np.asarray(point) / VOXEL) + 0.5) * VOXEL


def _grid(n: int, step_voxels: float = 1.0) -> np.ndarray:
    return np.arange(n) * step_voxels * VOXEL


def _echo_at(field: TissueField, point) -> float:
    """The echogenicity at one point: a 1 x 1 grid has no coarse grid, so it is the exact field."""
    return float(field.echogenicity_modulation(np.asarray(point, dtype=float), EX, EZ, np.zeros(1), np.zeros(1))[0, 0])


def _echo_exact(field: TissueField, origin, lateral_m, depth_m) -> np.ndarray:
    return np.array([[_echo_at(field, origin + x * EX + z * EZ) for x in lateral_m] for z in depth_m])


# --- scatterers -----------------------------------------------------------------------------------

def test_scatterers_are_float32_rows_by_depth_columns_by_lateral():
    real, imag = FIELD.scatterers(np.zeros(3) + 0.01, EX, EZ, _grid(30), _grid(20))
    assert real.shape == imag.shape == (20, 30)
    assert real.dtype == imag.dtype == np.float32


def test_scatterers_are_uniform_in_minus_one_one_and_independent():
    origin = _voxel_centre([0.01, -0.02, 0.03])
    ex, ez = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    real, imag = FIELD.scatterers(origin, ex, ez, _grid(300), _grid(200))  # one voxel per pixel
    for part in (real, imag):
        assert part.min() >= -1.0 and part.max() < 1.0
        assert part.mean() == pytest.approx(0.0, abs=0.01)
        assert part.var() == pytest.approx(1.0 / 3.0, rel=0.02)
        counts, _ = np.histogram(part, bins=10, range=(-1.0, 1.0))
        assert counts.min() > 0.95 * part.size / 10  # flat
    assert abs(np.corrcoef(real.ravel(), imag.ravel())[0, 1]) < 0.02
    # neighbouring voxels are uncorrelated (no visible lattice)
    assert abs(np.corrcoef(real[:, 1:].ravel(), real[:, :-1].ravel())[0, 1]) < 0.02
    assert abs(np.corrcoef(real[1:].ravel(), real[:-1].ravel())[0, 1]) < 0.02


def test_one_scatterer_per_voxel():
    ex, ez = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0])
    origin = _voxel_centre([0.02, 0.01, 0.04]) - 0.375 * VOXEL * (ex + ez)  # quarter-voxel pixels, inside voxels
    real, _ = FIELD.scatterers(origin, ex, ez, _grid(80, 0.25), _grid(40, 0.25))
    blocks = real.reshape(10, 4, 20, 4)
    np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1, :, :1], blocks.shape))
    values = blocks[:, 0, :, 0]
    assert np.mean(values[:, 1:] == values[:, :-1]) < 0.01  # the next voxel holds another scatterer
    assert np.mean(values[1:] == values[:-1]) < 0.01
    coarse = TissueField(3, voxel_m=2 * VOXEL).scatterers(origin, ex, ez, _grid(80, 0.25), _grid(40, 0.25))[0]
    assert len(np.unique(coarse)) < len(np.unique(real)) / 2  # bigger voxels, fewer scatterers


def test_scatterers_are_anchored_to_the_tissue():
    ex, ez = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    origin = _voxel_centre([-0.01, 0.015, 0.02])  # pixel centres at voxel centres
    real, imag = FIELD.scatterers(origin, ex, ez, _grid(60), _grid(50))
    # the probe slides 3 pixels laterally and 2 in depth: the same tissue point, the same scatterer
    moved = FIELD.scatterers(origin + 3 * VOXEL * ex + 2 * VOXEL * ez, ex, ez, _grid(60), _grid(50))
    np.testing.assert_array_equal(moved[0][:-2, :-3], real[2:, 3:])
    np.testing.assert_array_equal(moved[1][:-2, :-3], imag[2:, 3:])
    # the same points described with lateral and depth swapped: the transposed image
    swapped = FIELD.scatterers(origin, ez, ex, _grid(50), _grid(60))
    np.testing.assert_array_equal(swapped[0], real.T)


def test_scatterers_of_an_oblique_plane_are_anchored_to_the_tissue():
    origin = np.array([-0.01, 0.015, 0.02])
    real, _ = FIELD.scatterers(origin, EX, EZ, _grid(60), _grid(50))
    moved, _ = FIELD.scatterers(origin + 3 * VOXEL * EX + 2 * VOXEL * EZ, EX, EZ, _grid(60), _grid(50))
    # only points within float32 rounding (~1e-3 voxel) of a voxel face may fall the other way
    assert np.mean(moved[:-2, :-3] != real[2:, 3:]) < 0.005
    swapped, _ = FIELD.scatterers(origin, EZ, EX, _grid(50), _grid(60))
    assert np.mean(swapped != real.T) < 0.005


def test_scatterers_are_reproducible_and_depend_on_the_seed():
    origin = _voxel_centre([0.0, 0.0, 0.03])
    a = TissueField(3).scatterers(origin, EX, EZ, _grid(64), _grid(64))[0]
    np.testing.assert_array_equal(a, FIELD.scatterers(origin, EX, EZ, _grid(64), _grid(64))[0])
    b = TissueField(4).scatterers(origin, EX, EZ, _grid(64), _grid(64))[0]
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.05


@pytest.mark.parametrize("voxel_m", [0.0, -1e-4, math.nan])
def test_bad_voxel_size_is_rejected(voxel_m):
    with pytest.raises(ValueError, match="voxel_m"):
        TissueField(1, voxel_m=voxel_m)


# --- echogenicity -----------------------------------------------------------------------------------

def test_echogenicity_is_float32_on_the_plane_grid():
    plane = ImagePlane(width_px=37, height_px=29)  # not multiples of the coarse step
    echo = FIELD.echogenicity_modulation(np.zeros(3), EX, EZ, plane.lateral_centres_m(), plane.depth_centres_m())
    assert echo.shape == (29, 37)
    assert echo.dtype == np.float32
    assert np.all(np.isfinite(echo))


def test_echogenicity_has_zero_mean_and_unit_deviation():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, size=(2000, 3))
    for seed in (0, 1, 2):
        values = np.array([_echo_at(TissueField(seed), p) for p in points])
        assert values.mean() == pytest.approx(0.0, abs=0.08)
        assert values.std() == pytest.approx(1.0, abs=0.08)


def test_echogenicity_varies_on_the_4_to_16_mm_scale():
    """Plane waves of unit total variance: the mean squared gradient is their mean k^2 (rad^2/m^2),
    between (2 pi / 16 mm)^2 and (2 pi / 4 mm)^2."""
    rng = np.random.default_rng(1)
    step = 1e-6
    for seed in (0, 5):
        field = TissueField(seed)
        sq = []
        for p in rng.uniform(-0.05, 0.05, size=(300, 3)):
            f0 = _echo_at(field, p)
            grad = [(_echo_at(field, p + step * e) - f0) / step for e in np.eye(3)]
            sq.append(np.dot(grad, grad))
        mean_k2 = np.mean(sq)
        assert (2 * np.pi / 16e-3) ** 2 * 0.8 < mean_k2 < (2 * np.pi / 4e-3) ** 2 * 1.2


def test_echogenicity_has_no_content_shorter_than_4_mm():
    # 200 mm lines of samples every 0.05 mm (single columns: the coarse grid only acts along depth)
    depth = np.arange(4000) * 0.05e-3
    freq = np.fft.rfftfreq(len(depth), d=0.05e-3)  # cycles per metre
    window = np.hanning(len(depth))
    for seed in range(6):
        field = TissueField(seed)
        for rotvec in ([0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 1.5, 0.0], [0.4, -0.9, 0.3]):
            rot = Rotation.from_rotvec(rotvec).as_matrix()
            line = field.echogenicity_modulation(np.array([0.0, 0.0, -0.1]), rot[:, 0], rot[:, 2],
                                                 np.zeros(1), depth)[:, 0]
            power = np.abs(np.fft.rfft((line - line.mean()) * window)) ** 2
            assert power[freq > 1.05 / 4e-3].sum() < 1e-3 * power.sum()


def test_coarse_evaluation_matches_the_exact_field():
    h = 5e-6  # fine pixels: the interpolation error vanishes, a misplaced coarse grid would not
    origin = np.array([0.01, 0.02, 0.05])
    lateral, depth = np.arange(37) * h - 0.3e-3, np.arange(29) * 1.3 * h + 1e-3
    echo = FIELD.echogenicity_modulation(origin, EX, EZ, lateral, depth)
    exact = _echo_exact(FIELD, origin, lateral, depth)
    inner = (slice(2, -2), slice(2, -2))  # the outer two rows/columns lie beyond the first coarse sample
    np.testing.assert_allclose(echo[inner], exact[inner], atol=1e-4)
    np.testing.assert_allclose(echo, exact, atol=1e-2)
    shifted = _echo_exact(FIELD, origin, lateral + h, depth)  # what a one-pixel offset would give
    assert np.abs(echo[inner] - shifted[inner]).max() > 5e-4


def test_coarse_evaluation_at_image_resolution_stays_close():
    plane = ImagePlane()
    lateral, depth = plane.lateral_centres_m()[:41], plane.depth_centres_m()[:33]
    origin = np.array([0.01, 0.02, 0.05])
    for seed in (3, 4):
        field = TissueField(seed)
        error = np.abs(field.echogenicity_modulation(origin, EX, EZ, lateral, depth)
                       - _echo_exact(field, origin, lateral, depth))
        assert error[2:-2, 2:-2].max() < 0.15  # of a unit-deviation field
        assert error.max() < 0.4


def test_echogenicity_is_anchored_to_the_tissue():
    h = 0.1e-3
    origin = np.array([0.0, 0.01, 0.04])
    lateral, depth = np.arange(64) * h, np.arange(48) * h
    echo = FIELD.echogenicity_modulation(origin, EX, EZ, lateral, depth)
    # slide by one coarse cell (4 pixels) in each direction: the same tissue, the same values
    moved = FIELD.echogenicity_modulation(origin + 4 * h * (EX + EZ), EX, EZ, lateral, depth)
    np.testing.assert_allclose(moved[2:-6, 2:-6], echo[6:-2, 6:-2], atol=1e-5)


def test_echogenicity_is_reproducible_and_depends_on_the_seed():
    lateral, depth = np.arange(64) * 0.5e-3, np.arange(64) * 0.5e-3
    a = TissueField(3).echogenicity_modulation(np.zeros(3), EX, EZ, lateral, depth)
    np.testing.assert_array_equal(a, FIELD.echogenicity_modulation(np.zeros(3), EX, EZ, lateral, depth))
    b = TissueField(4).echogenicity_modulation(np.zeros(3), EX, EZ, lateral, depth)
    assert np.abs(a - b).max() > 0.5

