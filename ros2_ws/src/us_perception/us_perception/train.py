"""``usscan train-seg``: train the seroma U-Net on simulated images or on a BUSI-layout folder.

Data: by default a labelled set rendered by the simulator (`us_perception.sim_dataset`: many
scenarios, probe poses around the standard plane, gains, noise, partial contact); with
``--data DIR`` a folder of real image/mask PNG pairs (`us_perception.busi_dataset`).

Training: the samples are split by group (a simulated scenario, or a single BUSI image) into a
training and a held-out part with a seeded shuffle; images and masks are resized to the network
grid; each batch is augmented (lateral flip, gain, gamma, additive noise); the loss is MONAI's
``DiceCELoss`` (soft Dice over the whole batch, so seroma-free frames do not make it degenerate,
+ binary cross-entropy on the logit); Adam with a cosine learning-rate
decay; the weights of the last epoch are kept (no selection on the held-out part, so its Dice is an
honest estimate).

Output (``--out DIR``): ``seroma_unet.pt`` (`us_perception.unet_model` weights file),
``model_card.json`` and ``model_card.md``. The held-out Dice in the card is measured by
`us_perception.Segmenter` on the written weights, at each image's own resolution.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import math
import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# On a shared machine OpenMP's default busy-waiting makes 2 torch threads several times slower than
# 1 (measured here: ~3 s vs 0.2 s per training step); passive waiting must be chosen before torch
# loads the OpenMP runtime, i.e. before `import torch`. An explicit setting in the environment wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from monai.losses import DiceCELoss  # noqa: E402
from tqdm import tqdm  # noqa: E402

from .busi_dataset import LabelledImage, load_busi_folder
from .segmenter import Segmenter, remove_small_components
from .unet_model import UNetConfig, build_unet, image_to_tensor, resize_image, resize_mask, save_weights

WEIGHTS_NAME = "seroma_unet.pt"
CARD_JSON = "model_card.json"
CARD_MD = "model_card.md"


# --- metrics ----------------------------------------------------------------------------------
def dice_score(pred: np.ndarray, truth: np.ndarray) -> float:
    """Dice 2|P n T| / (|P| + |T|) of two boolean masks; 1.0 when both are empty.

    Args:
        pred: the predicted mask.
        truth: the true mask (the same shape).

    Returns:
        The Dice score in [0, 1].
    """
    p, t = np.asarray(pred, bool), np.asarray(truth, bool)
    total = int(p.sum()) + int(t.sum())
    return 1.0 if total == 0 else 2.0 * float(np.logical_and(p, t).sum()) / total


@dataclass(frozen=True)
class Evaluation:
    """Segmentation quality on a labelled set.

    dice_*: per-image Dice over the images whose truth shows the seroma (``n_with_seroma``).
    false_positive_rate: fraction of the ``n_empty`` seroma-free images with any predicted pixel.
    min_area_px: predicted components smaller than this were removed first (as the node does).
    """

    n_with_seroma: int
    dice_mean: float
    dice_median: float
    dice_p10: float
    dice_min: float
    n_empty: int
    false_positive_rate: float
    min_area_px: int

    def to_json(self) -> dict[str, Any]:
        """The fields as a JSON object, floats rounded to 4 decimals."""
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def evaluate(segment: Any, samples: list[LabelledImage], min_area_px: int = 0) -> Evaluation:
    """Run ``segment`` on every sample and score it.

    Args:
        segment: uint8 image -> bool mask (e.g. a `Segmenter`).
        samples: the labelled samples.
        min_area_px: predicted components smaller than this are removed first (as the node does).

    Returns:
        Dice statistics over the samples with a seroma and the false-positive rate over the others.
    """
    dices, false_pos, n_empty = [], 0, 0
    for s in samples:
        pred = remove_small_components(segment(s.image), min_area_px)
        if s.mask.any():
            dices.append(dice_score(pred, s.mask))
        else:
            n_empty += 1
            false_pos += int(pred.any())
    d = np.array(dices) if dices else np.array([math.nan])
    return Evaluation(len(dices), float(d.mean()), float(np.median(d)), float(np.percentile(d, 10)),
                      float(d.min()), n_empty, false_pos / n_empty if n_empty else 0.0, int(min_area_px))


# --- data -------------------------------------------------------------------------------------
def split_by_group(samples: list[LabelledImage], held_out_fraction: float,
                   seed: int) -> tuple[list[LabelledImage], list[LabelledImage]]:
    """Seeded split into (training, held-out); a group never straddles the two.

    Args:
        samples: the samples (a sample without a group is its own group).
        held_out_fraction: the fraction of groups held out, in (0, 1) (at least one group each side).
        seed: the random seed.

    Returns:
        (training samples, held-out samples).

    Raises:
        ValueError: the fraction is outside (0, 1) or there are fewer than 2 groups.
    """
    if not 0.0 < held_out_fraction < 1.0:
        raise ValueError(f"held-out fraction must be in (0, 1), got {held_out_fraction}")
    groups = sorted({s.group or s.name for s in samples})
    if len(groups) < 2:
        raise ValueError(f"need samples from at least 2 groups to hold some out, got {len(groups)}")
    order = np.random.default_rng(seed).permutation(len(groups))
    n_held = min(len(groups) - 1, max(1, round(held_out_fraction * len(groups))))
    held = {groups[i] for i in order[:n_held]}
    train = [s for s in samples if (s.group or s.name) not in held]
    test = [s for s in samples if (s.group or s.name) in held]
    return train, test


def to_grid(samples: list[LabelledImage], size: int) -> tuple[np.ndarray, np.ndarray]:
    """Stack the samples resized to the network grid.

    Args:
        samples: the labelled samples.
        size: the grid size S (pixels).

    Returns:
        (images uint8 (N, S, S), masks bool (N, S, S)).
    """
    images = np.stack([resize_image(s.image, size) for s in samples])
    masks = np.stack([resize_mask(s.mask, size) for s in samples])
    return images, masks


# --- augmentation -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Augmentation:
    """Per-sample random changes of a batch (x in [0, 1]).

    flip_p: probability of a lateral (left-right) flip of image and mask;
    gain: range of a multiplicative gain, drawn log-uniformly; gamma: range of an exponent x**g;
    noise_std: range of the standard deviation of additive Gaussian noise.
    """

    flip_p: float = 0.5
    gain: tuple[float, float] = (0.6, 1.6)
    gamma: tuple[float, float] = (0.75, 1.35)
    noise_std: tuple[float, float] = (0.0, 0.06)

    def __call__(self, x: torch.Tensor, y: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        n = x.shape[0]

        def uniform(lo: float, hi: float) -> torch.Tensor:
            return (lo + (hi - lo) * torch.rand(n, 1, 1, 1, generator=gen))

        flip = torch.rand(n, generator=gen) < self.flip_p
        x, y = x.clone(), y.clone()
        x[flip] = x[flip].flip(-1)
        y[flip] = y[flip].flip(-1)
        gain = torch.exp(uniform(math.log(self.gain[0]), math.log(self.gain[1])))
        x = (x.clamp_min(1e-6) ** uniform(*self.gamma)) * gain
        x = x + uniform(*self.noise_std) * torch.randn(x.shape, generator=gen)
        return x.clamp_(0.0, 1.0), y

    def to_json(self) -> dict[str, Any]:
        """The augmentation ranges as a JSON object."""
        return {"lateral_flip_p": self.flip_p, "gain": list(self.gain), "gamma": list(self.gamma),
                "noise_std": list(self.noise_std)}


# --- training ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainSettings:
    """Optimisation settings: epochs, batch size, initial learning rate (Adam), seed."""

    epochs: int = 20
    batch_size: int = 16
    learning_rate: float = 3e-3
    seed: int = 0


def grid_dice(model: torch.nn.Module, images: np.ndarray, masks: np.ndarray, batch: int = 32) -> float:
    """Mean per-image Dice on the network grid over images with a seroma (quick per-epoch check).

    Args:
        model: the network (put in eval mode).
        images: uint8 images (N, S, S).
        masks: bool masks (N, S, S).
        batch: images per forward pass.

    Returns:
        The mean Dice, NaN when no image shows a seroma.
    """
    model.eval()
    scores = []
    with torch.inference_mode():
        for i in range(0, len(images), batch):
            pred = (model(image_to_tensor(images[i:i + batch])) > 0).numpy()[:, 0]
            scores += [dice_score(p, t) for p, t in zip(pred, masks[i:i + batch]) if t.any()]
    return float(np.mean(scores)) if scores else math.nan


def train_unet(config: UNetConfig, settings: TrainSettings, train_x: np.ndarray, train_y: np.ndarray,
               val_x: np.ndarray, val_y: np.ndarray, augmentation: Augmentation = Augmentation(),
               progress: bool = True, log: Any = print) -> tuple[torch.nn.Module, list[dict[str, float]]]:
    """Train a fresh U-Net on grid-sized arrays.

    Args:
        config: the U-Net architecture.
        settings: epochs, batch size, learning rate and seed.
        train_x: training images, uint8 (N, S, S).
        train_y: training masks, bool (N, S, S).
        val_x: held-out images, uint8 (M, S, S).
        val_y: held-out masks, bool (M, S, S).
        augmentation: the training-time augmentation.
        progress: show a progress bar per epoch.
        log: prints one line per epoch.

    Returns:
        (the model in eval mode, per-epoch history of loss and held-out grid Dice).
    """
    torch.manual_seed(settings.seed)
    gen = torch.Generator().manual_seed(settings.seed)
    model = build_unet(config)
    loss_fn = DiceCELoss(sigmoid=True, batch=True)
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    steps_per_epoch = max(1, math.ceil(len(train_x) / settings.batch_size))
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=settings.learning_rate, total_steps=settings.epochs * steps_per_epoch, pct_start=0.1)
    x_all = image_to_tensor(train_x)
    y_all = torch.from_numpy(train_y).unsqueeze(1).to(torch.float32)
    history = []
    for epoch in range(1, settings.epochs + 1):
        model.train()
        order = torch.randperm(len(x_all), generator=gen)
        total, count = 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}/{settings.epochs}", unit="batch",
                   disable=not progress, leave=False, dynamic_ncols=True)
        for step in bar:
            idx = order[step * settings.batch_size:(step + 1) * settings.batch_size]
            x, y = augmentation(x_all[idx], y_all[idx], gen)
            optimiser.zero_grad(set_to_none=True)
            loss = loss_fn(model(x), y)
            loss.backward()
            optimiser.step()
            schedule.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}")
        bar.close()
        val_dice = grid_dice(model, val_x, val_y)
        history.append({"epoch": epoch, "train_loss": total / count, "held_out_dice_grid": val_dice})
        log(f"epoch {epoch:3d}/{settings.epochs}  loss {total / count:.4f}  held-out Dice (grid) {val_dice:.4f}")
    return model.eval(), history


# --- model card -------------------------------------------------------------------------------
def card_markdown(card: dict[str, Any]) -> str:
    """The human-readable model card (same facts as the JSON)."""
    ev, data, tr = card["held_out"], card["data"], card["training"]
    arch = card["architecture"]
    lines = [
        "# Model card: seroma U-Net",
        "",
        f"- weights: `{card['weights']}` ({card['weights_bytes'] / 1e6:.2f} MB, "
        f"sha256 `{card['weights_sha256'][:16]}...`), "
        f"{card['parameters']} parameters",
        f"- architecture: MONAI 2-D UNet, channels {arch['channels']}, strides {arch['strides']}, "
        f"{arch['num_res_units']} residual unit(s); runs on a {arch['image_size']} x {arch['image_size']} grid "
        "(images resized in, logits resized back to the image size)",
        f"- output: seroma probability, threshold {card['threshold']}",
        f"- trained: {card['date_utc']} with `{card['command_line']}`",
        "",
        "## Data",
        "",
        f"- source: {data['source']}",
        f"- {data['n_samples']} images ({data['n_train']} training, {data['n_held_out']} held out; split by "
        f"{data['split_unit']} with seed {data['split_seed']}), image sizes {data['image_sizes']}",
    ]
    lines += [f"- {k}: {v}" for k, v in data.get("details", {}).items()]
    lines += [
        "",
        "## Training",
        "",
        f"- {tr['epochs']} epochs, batch {tr['batch_size']}, Adam + one-cycle LR (max {tr['learning_rate']}), "
        f"loss {tr['loss']}, seed {tr['seed']}",
        f"- augmentations: {json.dumps(tr['augmentation'])}",
        f"- {tr['threads']} CPU threads, {tr['wall_time_s']:.0f} s; final training loss {tr['final_train_loss']:.4f}",
        "",
        "## Held-out evaluation (Segmenter on the written weights, native resolution)",
        "",
        f"Predicted components under {ev['min_area_px']} px removed first (the node's default `min_area_px`).",
        "",
        "| images with seroma | Dice mean | median | p10 | min | seroma-free images | false-positive rate |",
        "|---|---|---|---|---|---|---|",
        f"| {ev['n_with_seroma']} | {ev['dice_mean']:.4f} | {ev['dice_median']:.4f} | {ev['dice_p10']:.4f} | "
        f"{ev['dice_min']:.4f} | {ev['n_empty']} | {ev['false_positive_rate']:.3f} |",
        "",
        "Per-epoch history (loss, held-out Dice on the network grid) is in the JSON card.",
    ]
    return "\n".join(lines) + "\n"


def _command_line() -> str:
    argv = sys.argv[1:] if Path(sys.argv[0]).name in ("cli.py", "usscan") else sys.argv
    return " ".join(["usscan", *map(shlex.quote, argv)]) if argv[:1] == ["train-seg"] else shlex.join(sys.argv)


# --- command ----------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``usscan train-seg``."""
    src = parser.add_argument_group("data (default: render a simulated set)")
    src.add_argument("--data", type=Path, help="train on this folder of BUSI-layout PNG pairs instead")
    src.add_argument("--scenarios", type=Path, help="simulated: scenario file to render (default: draw them)")
    src.add_argument("--scenario-count", type=int, default=200, help="simulated: scenarios to draw (default 200)")
    src.add_argument("--poses-per-scenario", type=int, default=16,
                     help="simulated: probe poses rendered per scenario (default 16)")
    src.add_argument("--data-seed", type=int, default=1000,
                     help="simulated: seed of scenarios and poses (default 1000)")
    net = parser.add_argument_group("network")
    net.add_argument("--image-size", type=int, default=UNetConfig.image_size,
                     help=f"side of the network grid, px (default {UNetConfig.image_size})")
    net.add_argument("--channels", default=",".join(map(str, UNetConfig.channels)),
                     help="channels per level, comma-separated (default %(default)s); strides are all 2")
    net.add_argument("--res-units", type=int, default=UNetConfig.num_res_units, help="residual units (default 1)")
    opt = parser.add_argument_group("training")
    opt.add_argument("--epochs", type=int, default=TrainSettings.epochs)
    opt.add_argument("--batch-size", type=int, default=TrainSettings.batch_size)
    opt.add_argument("--lr", type=float, default=TrainSettings.learning_rate, help="peak learning rate (Adam)")
    opt.add_argument("--seed", type=int, default=TrainSettings.seed, help="seed of split, init and augmentation")
    opt.add_argument("--held-out", type=float, default=0.15, help="fraction of groups held out (default 0.15)")
    opt.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    opt.add_argument("--threshold", type=float, default=0.5,
                     help="probability threshold of the held-out evaluation (recorded in the card)")
    opt.add_argument("--min-area-px", type=int, default=20,
                     help="held-out evaluation drops predicted components smaller than this, "
                     "as the node does (default 20)")
    parser.add_argument("--out", type=Path, required=True,
                        help=f"output folder for {WEIGHTS_NAME}, {CARD_JSON}, {CARD_MD}")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _load_samples(args: argparse.Namespace, log: Any) -> tuple[list[LabelledImage], dict[str, Any]]:
    if args.data is not None:
        samples = load_busi_folder(args.data)
        return samples, {"source": f"BUSI-layout folder {args.data}", "split_unit": "image", "details": {}}
    from .sim_dataset import SimDataSpec, render_samples  # the simulator is only needed here

    spec = SimDataSpec(scenario_count=args.scenario_count, poses_per_scenario=args.poses_per_scenario,
                       seed=args.data_seed, scenario_file=args.scenarios)
    samples = render_samples(spec, progress=not args.quiet, log=log)
    return samples, {"source": "simulated (us_sim_bridge renderer)", "split_unit": "scenario",
                     "details": spec.describe()}


def run(args: argparse.Namespace) -> int:
    """Train, write weights + model card, print the held-out Dice."""
    log = print if args.quiet else tqdm.write
    channels = tuple(int(c) for c in str(args.channels).split(",") if c.strip())
    config = UNetConfig(image_size=args.image_size, channels=channels, strides=(2,) * (len(channels) - 1),
                        num_res_units=args.res_units)
    settings = TrainSettings(epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr, seed=args.seed)
    if settings.epochs < 1 or settings.batch_size < 1 or not settings.learning_rate > 0:
        raise ValueError("--epochs and --batch-size must be >= 1 and --lr > 0")
    if not 0.0 < args.threshold < 1.0:
        raise ValueError(f"--threshold must be in (0, 1), got {args.threshold}")
    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    started = time.perf_counter()

    samples, data_info = _load_samples(args, log)
    train, held = split_by_group(samples, args.held_out, args.seed)
    log(f"{len(samples)} images: {len(train)} training, {len(held)} held out ({data_info['source']})")
    train_x, train_y = to_grid(train, config.image_size)
    val_x, val_y = to_grid(held, config.image_size)
    augmentation = Augmentation()
    model, history = train_unet(config, settings, train_x, train_y, val_x, val_y, augmentation,
                                progress=not args.quiet, log=log)

    args.out.mkdir(parents=True, exist_ok=True)
    weights = args.out / WEIGHTS_NAME
    save_weights(weights, model, config)
    evaluation = evaluate(Segmenter(weights, threshold=args.threshold), held, args.min_area_px)
    wall = time.perf_counter() - started
    blob = weights.read_bytes()
    sizes = sorted({f"{s.image.shape[1]}x{s.image.shape[0]}" for s in samples})
    card = {
        "model": "seroma U-Net",
        "weights": WEIGHTS_NAME,
        "weights_bytes": len(blob),
        "weights_sha256": hashlib.sha256(blob).hexdigest(),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "architecture": config.to_json(),
        "threshold": args.threshold,
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command_line": _command_line(),
        "arguments": {k: (str(v) if isinstance(v, os.PathLike) else v) for k, v in vars(args).items()},
        "data": {**data_info, "n_samples": len(samples), "n_train": len(train), "n_held_out": len(held),
                 "split_seed": args.seed, "image_sizes": sizes[:5] + (["..."] if len(sizes) > 5 else [])},
        "training": {"epochs": settings.epochs, "batch_size": settings.batch_size,
                     "learning_rate": settings.learning_rate, "seed": settings.seed,
                     "loss": "monai DiceCELoss(sigmoid=True, batch=True)", "augmentation": augmentation.to_json(),
                     "threads": args.threads, "wall_time_s": round(wall, 1),
                     "final_train_loss": round(history[-1]["train_loss"], 5),
                     "software": {"torch": torch.__version__, "python": platform.python_version()}},
        "held_out": evaluation.to_json(),
        "history": [{k: round(v, 5) if isinstance(v, float) else v for k, v in h.items()} for h in history],
    }
    (args.out / CARD_JSON).write_text(json.dumps(card, indent=1) + "\n")
    (args.out / CARD_MD).write_text(card_markdown(card))
    log(f"held-out Dice {evaluation.dice_mean:.4f} (median {evaluation.dice_median:.4f}, "
        f"{evaluation.n_with_seroma} images with seroma; false positives on {evaluation.false_positive_rate:.1%} "
        f"of {evaluation.n_empty} seroma-free images); {wall:.0f} s")
    log(f"wrote {weights}, {args.out / CARD_JSON}, {args.out / CARD_MD}")
    return 0
