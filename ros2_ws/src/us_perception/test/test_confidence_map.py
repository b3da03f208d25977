"""Exact confidence map against MONAI's reference, and the stream mapper against the exact map."""

import numpy as np
import pytest

from us_perception import ConfidenceMapper, confidence_map
from us_perception.confidence.lattice import edge_weights, lattice_pattern
from us_perception.synthetic_bmode import StreamSpec, bmode_stream

monai_cm = pytest.importorskip("monai.data.ultrasound_confidence_map")


def reference(image: np.ndarray, **params: float) -> np.ndarray:
    return monai_cm.UltrasoundConfidenceMap(mode="B", sink_mode="all", **params)(image)


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return list(bmode_stream(6, StreamSpec(height=128, width=128, seed=3)))


def reference_images(frames: list[np.ndarray]) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    return [
        frames[0],  # speckle, attenuation, anechoic blob, lost-contact columns (uint8)
        frames[4][:70, 11:101],  # non-square crop
        (rng.random((40, 33)) * 255).astype(np.uint8),  # pure noise
        frames[2].astype(np.float32) / 255.0,  # float image
        np.full((12, 9), 77, dtype=np.uint8),  # constant image: all differences zero
        rng.random((3, 5)),  # a single row of unknowns
        rng.random((5, 1)),  # a single column: vertical edges only
    ]


def test_exact_matches_monai_on_several_images(frames: list[np.ndarray]) -> None:
    for image in reference_images(frames):
        ours = confidence_map(image)
        assert ours.shape == image.shape and ours.dtype == np.float64
        assert np.abs(ours - reference(image)).max() <= 1e-4, image.shape


def test_exact_matches_monai_at_full_size_and_other_parameters() -> None:
    image = next(bmode_stream(1, StreamSpec(seed=11)))  # 256 x 256
    assert np.abs(confidence_map(image) - reference(image)).max() <= 1e-4
    small = image[::4, ::4]
    params = dict(alpha=1.0, beta=40.0, gamma=0.2)
    assert np.abs(confidence_map(small, **params) - reference(small, **params)).max() <= 1e-4


def test_map_is_a_probability_with_source_and_sink_rows(frames: list[np.ndarray]) -> None:
    conf = confidence_map(frames[1])
    assert conf.min() >= 0.0 and conf.max() <= 1.0
    assert np.all(conf[0] == 1.0) and np.all(conf[-1] == 0.0)
    # Deeper is less confident on average (the walk has farther to go to the probe).
    assert np.all(np.diff(conf.mean(axis=1)) <= 1e-12)


def test_lost_contact_columns_have_lower_confidence_than_tissue() -> None:
    spec = StreamSpec(height=96, width=96, contact_loss_period=8, seed=5)
    frame = list(bmode_stream(5, spec))[4]  # mid-episode: left columns dark
    dark = frame[:, :6].mean() < 10
    assert dark
    conf = confidence_map(frame)
    assert conf[20:60, :6].mean() < conf[20:60, 40:56].mean()


def test_edge_weights_follow_the_reference_normalisation() -> None:
    image = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    vertical, diagonal, anti, horizontal = edge_weights(image, beta=90.0, gamma=0.05)
    # Largest s is 1/1 + 0.05 on a non-vertical edge -> after the second normalisation s = 1.
    assert horizontal.min() == pytest.approx(np.exp(-90.0) + 1e-5)
    # A vertical edge with the largest difference: s = 1 / 1.05.
    assert vertical.min() == pytest.approx(np.exp(-90.0 / 1.05) + 1e-5)
    # Zero difference on a penalised edge: s = 0.05 / 1.05.
    assert diagonal.max() == pytest.approx(np.exp(-90.0 * 0.05 / 1.05) + 1e-5)
    assert anti.shape == (2, 2) and horizontal.shape == (3, 2)


def test_pattern_is_symmetric_positive_definite_laplacian() -> None:
    image = np.random.default_rng(0).random((6, 5))
    pattern = lattice_pattern(6, 5)
    values, rhs = pattern.values(edge_weights(image, 90.0, 0.05))
    n = pattern.n_unknowns
    lower = np.zeros((n, n))
    lower[pattern.rows, pattern.cols] = values
    full = lower + np.tril(lower, -1).T
    assert np.all(np.linalg.eigvalsh(full) > 0)
    # Row sums = weight to the seed rows: rhs (source) on the first unknown row, > 0 on the last.
    sums = full.sum(axis=1).reshape(4, 5)
    assert np.allclose(sums[0], rhs[:5]) and np.all(sums[-1] > 0) and np.allclose(sums[1:-1], 0, atol=1e-12)


@pytest.mark.parametrize(
    "bad",
    [np.zeros((2, 10)), np.zeros((10,)), np.zeros((4, 4, 3)), np.array([[1.0, np.nan], [0, 0], [0, 0]]),
     np.zeros((5, 0)), np.array([["a"] * 3] * 3)],
)
def test_bad_images_raise_value_error(bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        confidence_map(bad)
    with pytest.raises(ValueError):
        ConfidenceMapper()(bad)


@pytest.mark.parametrize("params", [dict(beta=0.0), dict(alpha=-1.0), dict(gamma=float("nan"))])
def test_bad_parameters_raise_value_error(params: dict) -> None:
    with pytest.raises(ValueError):
        confidence_map(np.zeros((5, 5)), **params)
    with pytest.raises(ValueError):
        ConfidenceMapper(**params)


def test_mapper_matches_exact_on_a_moving_probe_stream() -> None:
    spec = StreamSpec(height=192, width=160, shift_px_per_frame=1.5, seed=21)
    mapper = ConfidenceMapper()
    for frame in bmode_stream(5, spec):
        assert np.abs(mapper(frame) - confidence_map(frame)).max() <= 1e-3
    assert mapper.solves == 5


def test_mapper_reuses_an_identical_frame_and_handles_a_new_shape(frames: list[np.ndarray]) -> None:
    mapper = ConfidenceMapper()
    first = mapper(frames[0])
    again = mapper(frames[0].copy())
    assert mapper.solves == 1 and mapper.reuses == 1
    assert np.array_equal(first, again)
    again[:] = 0.0  # the caller owns the returned array
    assert np.array_equal(mapper(frames[0]), first)
    crop = frames[1][:50, :40]
    assert np.abs(mapper(crop) - confidence_map(crop)).max() <= 1e-10
    assert mapper.solves == 2


def test_downsampled_mapper_gives_a_full_size_map_close_in_the_mean(frames: list[np.ndarray]) -> None:
    fast = ConfidenceMapper(downsample=2)(frames[3])
    exact = confidence_map(frames[3])
    assert fast.shape == exact.shape and fast.min() >= 0.0 and fast.max() <= 1.0
    assert np.abs(fast - exact).mean() < 0.15
    with pytest.raises(ValueError):
        ConfidenceMapper(downsample=0)
    with pytest.raises(ValueError):
        ConfidenceMapper(downsample=50)(frames[0])


def test_mapper_matches_exact_on_simulator_frames_of_a_moving_probe() -> None:
    scenario_mod = pytest.importorskip("us_sim_bridge.scenario")
    renderer = pytest.importorskip("us_sim_bridge.ultrasound_renderer")
    phantom = scenario_mod.generate_scenarios(1, seed=4242)[0].phantom()
    polar, azimuth = phantom.centred_probe_angles()
    mapper = ConfidenceMapper()
    previous = None
    for k in range(3):
        pose = phantom.probe_pose(polar + 0.004 * k, azimuth, 0.4, 0.003)
        image, _ = renderer.render(phantom, pose, np.random.default_rng(k), tissue_seed=77)
        conf = mapper(image)
        assert np.abs(conf - confidence_map(image)).max() <= 1e-3
        if previous is not None:  # the stream really changes the map: warm starts would not be enough
            assert np.abs(conf - previous).max() > 1e-2
        previous = conf
