"""The committed U-Net weights: they match their model card, load by default, and reach the card's
held-out Dice on freshly rendered images (scenario and noise seeds never used in training)."""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest
import torch

from us_perception.segmenter import DEFAULT_WEIGHTS, Segmenter
from us_perception.sim_dataset import SimDataSpec, render_samples
from us_perception.train import evaluate

CARD = DEFAULT_WEIGHTS.parent / "model_card.json"
MARGIN = 0.03  # allowed shortfall against the card (sampling noise of a fresh set of ~200 frames)


@pytest.fixture(scope="module")
def card():
    return json.loads(CARD.read_text())


def test_card_describes_the_committed_weights(card):
    blob = DEFAULT_WEIGHTS.read_bytes()
    assert hashlib.sha256(blob).hexdigest() == card["weights_sha256"]
    assert len(blob) == card["weights_bytes"] < 5_000_000
    assert card["held_out"]["dice_mean"] >= 0.90
    assert card["data"]["source"].startswith("simulated")
    assert (DEFAULT_WEIGHTS.parent / "model_card.md").is_file()
    state = torch.load(DEFAULT_WEIGHTS, weights_only=True)
    assert state["config"] == card["architecture"]


def test_fresh_renders_reach_the_card_dice(card):
    torch.set_num_threads(2)
    seg = Segmenter()  # None -> the committed weights
    assert seg.weights == DEFAULT_WEIGHTS
    # seeds far from the training default (1000) and from the card's own data seed
    assert card["arguments"]["data_seed"] != 424242
    fresh = render_samples(SimDataSpec(scenario_count=24, poses_per_scenario=10, seed=424242),
                           progress=False, log=lambda _: None)
    result = evaluate(seg, fresh, card["held_out"]["min_area_px"])
    assert result.n_with_seroma >= 120
    target = max(0.90, card["held_out"]["dice_mean"] - MARGIN)
    assert result.dice_mean >= target, f"fresh Dice {result.dice_mean:.4f} < {target:.4f} ({result})"
    assert result.false_positive_rate <= card["held_out"]["false_positive_rate"] + 0.15


def test_import_does_not_load_torch():
    code = ("import sys, us_perception; assert 'torch' not in sys.modules; "
            "assert 'Segmenter' in dir(us_perception); us_perception.Segmenter; assert 'torch' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
