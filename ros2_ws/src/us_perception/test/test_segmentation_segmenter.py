"""`Segmenter`: input checks, output shape, weights files, small-component removal."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from us_perception.segmenter import Segmenter, remove_small_components
from us_perception.unet_model import UNetConfig, build_unet, load_weights, save_weights


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory):
    config = UNetConfig(image_size=32, channels=(4, 8), strides=(2,), num_res_units=1)
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("w") / "tiny.pt"
    save_weights(path, build_unet(config), config)
    return path


@pytest.mark.parametrize("bad, message", [
    (np.zeros((8, 8, 3), np.uint8), "2-D"),
    (np.zeros(8, np.uint8), "2-D"),
    (np.zeros((8, 8), np.float32), "uint8"),
    (np.zeros((8, 8), np.uint16), "uint8"),
    (np.zeros((0, 8), np.uint8), "empty"),
    ([[0, 1], [2, 3]], "numpy array"),
])
def test_bad_images_raise_value_error(tiny_weights, bad, message):
    seg = Segmenter(tiny_weights)
    with pytest.raises(ValueError, match=message):
        seg(bad)


@pytest.mark.parametrize("shape", [(256, 256), (97, 203), (20, 10)])
def test_mask_has_the_image_shape(tiny_weights, shape):
    seg = Segmenter(tiny_weights)
    image = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    mask = seg(image)
    assert mask.shape == shape and mask.dtype == bool
    prob = seg.probability(image)
    assert prob.shape == shape and np.all((prob >= 0) & (prob <= 1))
    np.testing.assert_array_equal(mask, prob > 0.5)


def test_threshold_orders_masks(tiny_weights):
    image = np.random.default_rng(2).integers(0, 256, (64, 64), dtype=np.uint8)
    low, high = Segmenter(tiny_weights, threshold=0.2)(image), Segmenter(tiny_weights, threshold=0.8)(image)
    assert np.all(high <= low)  # a higher threshold never adds pixels
    with pytest.raises(ValueError, match="threshold"):
        Segmenter(tiny_weights, threshold=1.0)


def test_weights_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        Segmenter(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not torch")
    with pytest.raises(ValueError, match="junk.pt"):
        load_weights(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"a": torch.zeros(2)}, foreign)
    with pytest.raises(ValueError, match="not a seroma U-Net weights file"):
        load_weights(foreign)


def test_weights_round_trip(tiny_weights):
    model, config = load_weights(tiny_weights)
    again = build_unet(config)
    again.load_state_dict(torch.load(tiny_weights, weights_only=True)["state_dict"])
    x = torch.rand(1, 1, 32, 32)
    with torch.inference_mode():
        torch.testing.assert_close(model(x), again.eval()(x))


def test_remove_small_components():
    mask = np.zeros((20, 20), bool)
    mask[2:4, 2:4] = True  # 4 px
    mask[10:16, 10:16] = True  # 36 px
    kept = remove_small_components(mask, 5)
    assert kept.sum() == 36 and kept[12, 12] and not kept[2, 2]
    np.testing.assert_array_equal(remove_small_components(mask, 0), mask)
    assert not remove_small_components(mask, 100).any()


def test_segmenter_runs_on_its_own_thread_count_and_restores_the_callers(tiny_weights, monkeypatch) -> None:
    image = np.full((40, 50), 90, np.uint8)
    seen: list[int] = []
    seg = Segmenter(tiny_weights, threads=1)
    forward = seg._model.forward
    monkeypatch.setattr(seg._model, "forward", lambda x: (seen.append(torch.get_num_threads()), forward(x))[1])
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seg(image)
        assert seen == [1] and torch.get_num_threads() == 2
        seen.clear()
        untouched = Segmenter(tiny_weights, threads=None)  # None leaves the process setting alone
        monkeypatch.setattr(untouched._model, "forward",
                            lambda x: (seen.append(torch.get_num_threads()), forward(x))[1])
        untouched(image)
        assert seen == [2]
    finally:
        torch.set_num_threads(previous)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            Segmenter(tiny_weights, threads=bad)
