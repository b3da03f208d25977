"""``usscan train-seg``: one tiny run on a tiny BUSI folder, splits, augmentation, metrics, errors."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from us_perception import train
from us_perception.busi_dataset import LabelledImage
from us_perception.segmenter import Segmenter


def _tiny_folder(root: Path, count: int = 6) -> Path:
    """Speckle images (varied sizes, some RGB) with a dark disc and its mask."""
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(3)
    for i in range(count):
        h, w = 48 + 4 * i, 64
        image = rng.rayleigh(60.0, (h, w)).clip(0, 255).astype(np.uint8)
        mask = np.zeros((h, w), np.uint8)
        cv2.circle(mask, (int(rng.integers(15, 50)), int(rng.integers(15, h - 15))), 10, 255, -1)
        image[mask > 0] //= 6
        assert cv2.imwrite(str(root / f"img{i}.png"), cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if i % 2 else image)
        assert cv2.imwrite(str(root / f"img{i}_mask.png"), mask)
    return root


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_one_tiny_epoch_writes_weights_and_card(tmp_path):
    data = _tiny_folder(tmp_path / "data")
    out = tmp_path / "model"
    args = _args("--data", str(data), "--out", str(out), "--epochs", "1", "--batch-size", "4",
                 "--image-size", "32", "--channels", "4,8", "--held-out", "0.34", "--quiet")
    assert train.run(args) == 0

    card = json.loads((out / train.CARD_JSON).read_text())
    assert card["data"]["n_samples"] == 6
    assert card["data"]["n_train"] + card["data"]["n_held_out"] == 6 and card["data"]["n_held_out"] == 2
    assert card["training"]["epochs"] == 1 and len(card["history"]) == 1
    assert card["architecture"] == {"image_size": 32, "channels": [4, 8], "strides": [2], "num_res_units": 1}
    assert card["held_out"]["n_with_seroma"] == 2
    assert 0.0 <= card["held_out"]["dice_mean"] <= 1.0
    assert "BUSI" in card["data"]["source"] and card["date_utc"].endswith("Z")
    md = (out / train.CARD_MD).read_text()
    assert "Held-out evaluation" in md and f"{card['held_out']['dice_mean']:.4f}" in md

    # the weights load with weights_only=True and rebuild the network
    blob = torch.load(out / train.WEIGHTS_NAME, weights_only=True)
    assert blob["config"]["channels"] == [4, 8]
    seg = Segmenter(out / train.WEIGHTS_NAME)
    assert seg.config.image_size == 32
    mask = seg(np.zeros((50, 70), np.uint8))
    assert mask.shape == (50, 70) and mask.dtype == bool


def test_bad_folder_fails_before_training_naming_the_file(tmp_path):
    data = _tiny_folder(tmp_path, 3)
    (data / "img1_mask.png").unlink()
    args = _args("--data", str(data), "--out", str(tmp_path / "m"), "--epochs", "1", "--quiet")
    with pytest.raises(ValueError, match=r"img1\.png.*without a mask"):
        train.run(args)
    assert not (tmp_path / "m").exists()


def test_split_keeps_groups_apart_and_is_seeded():
    samples = [LabelledImage(f"s{g}_p{k}", np.zeros((4, 4), np.uint8), np.zeros((4, 4), bool), f"s{g}")
               for g in range(10) for k in range(3)]
    a_train, a_held = train.split_by_group(samples, 0.2, seed=5)
    b_train, b_held = train.split_by_group(samples, 0.2, seed=5)
    assert [s.name for s in a_held] == [s.name for s in b_held]
    assert len(a_held) == 6 and len(a_train) == 24
    assert not {s.group for s in a_train} & {s.group for s in a_held}
    _, c_held = train.split_by_group(samples, 0.2, seed=6)
    assert {s.group for s in c_held} != {s.group for s in a_held}
    with pytest.raises(ValueError, match="at least 2 groups"):
        train.split_by_group(samples[:3], 0.2, seed=0)


def test_augmentation_flips_image_and_mask_together():
    x = torch.zeros(64, 1, 8, 8)
    x[:, :, :, :2] = 0.5  # a bright band on the left
    y = (x > 0).to(torch.float32)
    aug = train.Augmentation(flip_p=0.5, gain=(1.0, 1.0), gamma=(1.0, 1.0), noise_std=(0.0, 0.0))
    xa, ya = aug(x, y, torch.Generator().manual_seed(0))
    flipped = ya[:, 0, 0, -1] > 0
    assert 0 < int(flipped.sum()) < 64  # some flipped, some not
    torch.testing.assert_close((xa > 0.25).to(torch.float32), ya)  # image and mask still agree
    assert torch.all(xa >= 0) and torch.all(xa <= 1)


def test_dice_score():
    a = np.zeros((10, 10), bool)
    b = np.zeros((10, 10), bool)
    assert train.dice_score(a, b) == 1.0
    a[:5] = True
    assert train.dice_score(a, b) == 0.0
    b[:5, :5] = True
    assert train.dice_score(a, b) == pytest.approx(2 * 25 / (50 + 25))
