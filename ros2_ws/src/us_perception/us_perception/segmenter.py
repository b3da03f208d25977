"""`Segmenter`: a grey B-mode image in, the boolean seroma mask (same shape) out.

Wraps the U-Net of `us_perception.unet_model`: resize to the network grid, one forward pass
(``torch.inference_mode``), logits resized back to the image size, probability > threshold.
By default it loads the weights committed with the package (``models/seroma_unet.pt``, see the
model card beside them).

Threads: each call runs on ``threads`` torch intra-op threads (default 1) and puts the process's
own setting back afterwards, so its speed does not depend on the environment. Measured on the
2-core machine, 256 x 256 frames: 1 thread 2.5 ms whatever OMP_WAIT_POLICY says; 2 threads
2.2 ms with OpenMP's default busy-waiting (which steals the cores the other nodes need) but 8.3 ms
with OMP_WAIT_POLICY=PASSIVE (every wake-up costs more than the work it shares).
"""
from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import torch

from .unet_model import UNetConfig, image_to_tensor, load_weights, logits_to_mask, resize_image

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "models" / "seroma_unet.pt"


def check_image(image: object) -> np.ndarray:
    """The image as a C-contiguous uint8 (H, W) array, or ValueError saying what is wrong."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim != 2:
        raise ValueError(f"image must be 2-D (rows = depth, columns = lateral), got shape {image.shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8 grey levels, got dtype {image.dtype}")
    if image.size == 0:
        raise ValueError(f"image is empty (shape {image.shape})")
    return np.ascontiguousarray(image)


def remove_small_components(mask: np.ndarray, min_area_px: int) -> np.ndarray:
    """``mask`` without its 8-connected components of fewer than ``min_area_px`` pixels.

    Args:
        mask: the mask (H, W), bool.
        min_area_px: the smallest component kept (pixels; <= 1 keeps all).

    Returns:
        The filtered mask (``mask`` itself when nothing is removed).
    """
    if min_area_px <= 1 or not mask.any():
        return mask
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_area_px
    keep[0] = False  # label 0 is the background
    return keep[labels]


class Segmenter:
    """Callable seroma segmenter: ``mask = Segmenter()(image)``.

    Args:
        weights: a weights file (`us_perception.unet_model` format); None -> the committed weights.
        threshold: seroma probability above which a pixel is in the mask, in (0, 1).
        device: torch device ("cpu").
        threads: torch intra-op threads for each call (>= 1; the process setting is restored after
            it), or None to leave torch's process-wide setting alone.

    Raises:
        ValueError: a bad threshold or thread count, or a weights file that cannot be read.
    """

    def __init__(self, weights: str | os.PathLike | None = None, threshold: float = 0.5,
                 device: str = "cpu", threads: int | None = 1) -> None:
        if not (isinstance(threshold, (int, float)) and 0.0 < float(threshold) < 1.0):
            raise ValueError(f"threshold must be a probability in (0, 1), got {threshold!r}")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads must be an integer >= 1 or None, got {threads!r}")
        self.threads = threads
        self.weights = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        self.threshold = float(threshold)
        self.device = torch.device(device)
        # plain NCHW: channels_last measured slower for this small network on the 96 x 96 grid
        model, config = load_weights(self.weights, str(self.device))
        self._model = model
        self.config: UNetConfig = config

    @property
    def model(self) -> torch.nn.Module:
        """The U-Net (eval mode) on the network grid: (N, 1, S, S) in [0, 1] -> logits."""
        return self._model

    def logits(self, image: np.ndarray) -> torch.Tensor:
        """Network output (1, 1, S, S) on the network grid for a checked uint8 (H, W) image."""
        grid = resize_image(check_image(image), self.config.image_size)
        x = image_to_tensor(grid[None]).to(self.device)
        with torch.inference_mode(), self._torch_threads():
            return self._model(x)

    @contextmanager
    def _torch_threads(self) -> Iterator[None]:
        """torch's intra-op thread count set to ``self.threads`` for the block, then restored."""
        previous = torch.get_num_threads()
        if self.threads is None or self.threads == previous:
            yield
            return
        torch.set_num_threads(self.threads)
        try:
            yield
        finally:
            torch.set_num_threads(previous)

    def probability(self, image: np.ndarray) -> np.ndarray:
        """Seroma probability per pixel, float32 (H, W) in [0, 1]."""
        image = check_image(image)
        logits = torch.nn.functional.interpolate(self.logits(image), size=image.shape, mode="bilinear",
                                                 align_corners=False)
        return torch.sigmoid(logits)[0, 0].cpu().numpy()

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """Boolean seroma mask of the image's shape (uint8 (H, W) in; ValueError on a bad image)."""
        image = check_image(image)
        with torch.inference_mode():
            return logits_to_mask(self.logits(image), image.shape, self.threshold)
