"""BUSI-layout loader: pairs, mask union, RGB -> grey, and errors that name the bad file."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from us_perception.busi_dataset import find_pairs, load_busi_folder


def _write(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), array)


def _disc(shape: tuple[int, int], centre: tuple[int, int], radius: int) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.circle(mask, centre, radius, 255, -1)
    return mask


def test_pairs_union_of_masks_and_rgb_to_grey(tmp_path):
    grey = np.random.default_rng(0).integers(0, 256, (40, 50), dtype=np.uint8)
    _write(tmp_path / "benign" / "a (1).png", grey)
    _write(tmp_path / "benign" / "a (1)_mask.png", _disc((40, 50), (10, 10), 5))
    _write(tmp_path / "benign" / "a (1)_mask_1.png", _disc((40, 50), (35, 25), 6))
    rgb = np.zeros((30, 20, 3), np.uint8)
    rgb[..., 2] = 200  # pure red in OpenCV's BGR order
    _write(tmp_path / "b.png", rgb)
    _write(tmp_path / "b_mask.png", np.zeros((30, 20), np.uint8))

    samples = {s.name: s for s in load_busi_folder(tmp_path)}
    assert sorted(samples) == ["b", "benign/a (1)"]
    a = samples["benign/a (1)"]
    np.testing.assert_array_equal(a.image, grey)
    union = (_disc((40, 50), (10, 10), 5) > 0) | (_disc((40, 50), (35, 25), 6) > 0)
    np.testing.assert_array_equal(a.mask, union)
    b = samples["b"]
    assert b.image.shape == (30, 20) and b.image.dtype == np.uint8
    assert abs(int(b.image[0, 0]) - round(0.299 * 200)) <= 1  # ITU-R 601 luma of red
    assert not b.mask.any()


def test_image_without_mask_is_named(tmp_path):
    _write(tmp_path / "ok.png", np.zeros((8, 8), np.uint8))
    _write(tmp_path / "ok_mask.png", np.zeros((8, 8), np.uint8))
    _write(tmp_path / "lonely.png", np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match=r"lonely\.png.*without a mask"):
        find_pairs(tmp_path)


def test_mask_without_image_is_named(tmp_path):
    _write(tmp_path / "ghost_mask.png", np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match=r"ghost_mask\.png.*without its image"):
        find_pairs(tmp_path)


def test_unreadable_png_is_named(tmp_path):
    _write(tmp_path / "x_mask.png", np.zeros((8, 8), np.uint8))
    (tmp_path / "x.png").write_bytes(b"this is not a png")
    with pytest.raises(ValueError, match=r"x\.png.*unreadable"):
        load_busi_folder(tmp_path)


def test_size_mismatch_is_named(tmp_path):
    _write(tmp_path / "y.png", np.zeros((8, 8), np.uint8))
    _write(tmp_path / "y_mask.png", np.zeros((8, 9), np.uint8))
    with pytest.raises(ValueError, match=r"y_mask\.png.*differs from its image y\.png"):
        load_busi_folder(tmp_path)


def test_sixteen_bit_image_is_refused(tmp_path):
    _write(tmp_path / "z.png", np.zeros((8, 8), np.uint16))
    _write(tmp_path / "z_mask.png", np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match=r"z\.png.*uint16"):
        load_busi_folder(tmp_path)


def test_empty_or_missing_folder(tmp_path):
    with pytest.raises(ValueError, match="no PNG images"):
        find_pairs(tmp_path)
    with pytest.raises(ValueError, match="not a folder"):
        find_pairs(tmp_path / "missing")
