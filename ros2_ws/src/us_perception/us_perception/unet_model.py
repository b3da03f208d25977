"""The seroma U-Net: architecture, weights file, and the image <-> network conversions.

The network is MONAI's 2-D ``UNet`` with one input channel (the grey B-mode image) and one output
channel (the seroma logit). It runs on a square ``image_size`` x ``image_size`` grid: an image of any
size is resized to that grid on the way in (area averaging), and the logits are resized back to the
image's own size (bilinear) before thresholding, so the mask always has the shape of the image.

Image convention (as everywhere in the project): row = depth (row 0 at the probe face),
column = lateral (along the array); grey levels uint8.

Weights file (``.pt``, read with ``torch.load(weights_only=True)``): a dict
``{"format": WEIGHTS_FORMAT, "config": UNetConfig.to_json(), "state_dict": ...}``, so the file
alone rebuilds the network.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from monai.networks.nets import UNet

WEIGHTS_FORMAT = "us_perception.seroma_unet/1"


@dataclass(frozen=True)
class UNetConfig:
    """Architecture of the seroma U-Net.

    image_size: side of the square grid the network runs on (pixels); must be divisible by the
        product of ``strides``.
    channels: feature channels per level (coarsest last).
    strides: down-sampling factor between consecutive levels (``len(channels) - 1`` entries).
    num_res_units: residual units per level (MONAI ``UNet``).
    """

    image_size: int = 96
    channels: tuple[int, ...] = (8, 16, 32, 64, 128)
    strides: tuple[int, ...] = (2, 2, 2, 2)
    num_res_units: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        object.__setattr__(self, "strides", tuple(int(s) for s in self.strides))
        if len(self.channels) < 2 or any(c < 1 for c in self.channels):
            raise ValueError(f"UNetConfig.channels must hold >= 2 positive numbers, got {self.channels}")
        if len(self.strides) != len(self.channels) - 1 or any(s < 1 for s in self.strides):
            raise ValueError(
                f"UNetConfig.strides must hold len(channels) - 1 = {len(self.channels) - 1} positive numbers, "
                f"got {self.strides}"
            )
        factor = int(np.prod(self.strides))
        if int(self.image_size) != self.image_size or self.image_size < factor or self.image_size % factor:
            raise ValueError(
                f"UNetConfig.image_size must be a positive multiple of {factor} (the product of the strides), "
                f"got {self.image_size}"
            )
        if int(self.num_res_units) != self.num_res_units or self.num_res_units < 0:
            raise ValueError(f"UNetConfig.num_res_units must be an integer >= 0, got {self.num_res_units}")

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON form (lists for the tuples)."""
        out = asdict(self)
        out["channels"] = list(self.channels)
        out["strides"] = list(self.strides)
        return out

    @classmethod
    def from_json(cls, obj: Any, source: str = "config") -> "UNetConfig":
        """Inverse of `to_json`.

        Args:
            obj: the decoded JSON object.
            source: names the object in error messages.

        Returns:
            The config.

        Raises:
            ValueError: a malformed object (naming ``source``).
        """
        if not isinstance(obj, dict):
            raise ValueError(f"{source}: U-Net config must be an object, got {type(obj).__name__}")
        try:
            return cls(image_size=int(obj["image_size"]), channels=tuple(obj["channels"]),
                       strides=tuple(obj["strides"]), num_res_units=int(obj["num_res_units"]))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{source}: malformed U-Net config {obj!r} ({exc})") from None


def build_unet(config: UNetConfig) -> torch.nn.Module:
    """A freshly initialised U-Net for ``config`` (1 input channel, 1 logit channel)."""
    return UNet(spatial_dims=2, in_channels=1, out_channels=1, channels=config.channels,
                strides=config.strides, num_res_units=config.num_res_units)


def save_weights(path: str | os.PathLike, model: torch.nn.Module, config: UNetConfig) -> None:
    """Write the weights file (see the module docstring).

    Args:
        path: the file to write.
        model: the network.
        config: its architecture (stored with the weights).
    """
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    torch.save({"format": WEIGHTS_FORMAT, "config": config.to_json(), "state_dict": state}, str(path))


def load_weights(path: str | os.PathLike, device: str = "cpu") -> tuple[torch.nn.Module, UNetConfig]:
    """Rebuild the U-Net from a weights file, in eval mode on ``device``.

    Args:
        path: the weights file.
        device: the torch device.

    Returns:
        (the model, its config).

    Raises:
        FileNotFoundError: the file is missing.
        ValueError: not a weights file of this format, or weights that do not match its config.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"U-Net weights not found: {path}")
    try:
        blob = torch.load(str(path), map_location=device, weights_only=True)
    except Exception as exc:  # torch raises several types, with pages of advice, for a corrupt / foreign file
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        raise ValueError(f"{path}: not a readable weights file (empty, truncated, corrupted or not a torch "
                         f"archive: {first})") from None
    if not isinstance(blob, dict) or blob.get("format") != WEIGHTS_FORMAT:
        raise ValueError(f"{path}: not a seroma U-Net weights file (expected format {WEIGHTS_FORMAT!r})")
    config = UNetConfig.from_json(blob.get("config"), str(path))
    model = build_unet(config)
    try:
        model.load_state_dict(blob["state_dict"])
    except (KeyError, RuntimeError) as exc:
        raise ValueError(f"{path}: weights do not match the U-Net config {config} ({exc})") from None
    return model.to(device).eval(), config


def resize_image(image: np.ndarray, size: int) -> np.ndarray:
    """uint8 (H, W) -> uint8 (size, size) by area averaging (bilinear when enlarging).

    Args:
        image: uint8 image (H, W).
        size: the target size (pixels).

    Returns:
        The resized image (size, size) (``image`` itself when already that size).
    """
    if image.shape == (size, size):
        return image
    shrink = image.shape[0] >= size and image.shape[1] >= size
    return cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def resize_mask(mask: np.ndarray, size: int) -> np.ndarray:
    """bool (H, W) -> bool (size, size): a target pixel is inside when >= half its area is.

    Args:
        mask: bool mask (H, W).
        size: the target size (pixels).

    Returns:
        The resized mask (size, size) (``mask`` itself when already that size).
    """
    if mask.shape == (size, size):
        return mask
    shrink = mask.shape[0] >= size and mask.shape[1] >= size
    frac = cv2.resize(mask.astype(np.float32), (size, size),
                      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return frac >= 0.5


def image_to_tensor(images: np.ndarray) -> torch.Tensor:
    """uint8 (N, S, S) already at the network size -> float tensor (N, 1, S, S) in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(images)).to(torch.float32).div_(255.0).unsqueeze(1)


def logits_to_mask(logits: torch.Tensor, shape: tuple[int, int], threshold: float) -> np.ndarray:
    """Network logits (1, 1, S, S) -> bool mask of ``shape`` (H, W): probability > ``threshold``.

    The logits are resized bilinearly to (H, W) first, so the boundary is placed at sub-pixel
    precision of the network grid rather than as blocky up-sampled pixels.

    Args:
        logits: the network output (1, 1, S, S).
        shape: the mask shape (H, W).
        threshold: the probability threshold, in (0, 1).

    Returns:
        The mask (H, W), bool.
    """
    if logits.shape[-2:] != tuple(shape):
        logits = torch.nn.functional.interpolate(logits, size=tuple(shape), mode="bilinear", align_corners=False)
    cut = float(np.log(threshold / (1.0 - threshold)))  # probability threshold -> logit threshold
    return (logits[0, 0] > cut).cpu().numpy()
