"""Synthetic B-mode-like frame streams of a moving probe, for tests and benchmarks.

Not a physical simulator (the simulator package renders the real scenes): a fixed tissue field
(echogenicity x fully developed speckle) is larger than the view, and the view window slides over
it the way the image moves under a translating probe. Each frame adds the effects that make the
confidence map non-trivial: depth attenuation, an anechoic blob (seroma) with posterior
enhancement, columns whose contact is lost (dark from the probe face down), and a little speckle
decorrelation between frames (out-of-plane motion).

Image convention: row = depth (row 0 at the probe face), column = lateral; uint8.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class StreamSpec:
    """Parameters of a synthetic stream (all lengths in pixels unless stated).

    shift_px_per_frame: lateral window shift per frame (1 px at 30 fps ~ 6 mm/s at 0.2 mm/px).
    depth_drift_px: amplitude of the slow up/down drift of the window (breathing, pressure).
    decorrelation: fraction of the speckle replaced by fresh speckle each frame, in [0, 1).
    attenuation_np: amplitude attenuation over the full depth, nepers.
    contact_loss_period: frames between episodes of lost contact at an image edge; 0 disables.
    """

    height: int = 256
    width: int = 256
    shift_px_per_frame: float = 1.0
    depth_drift_px: float = 3.0
    decorrelation: float = 0.05
    attenuation_np: float = 2.5
    contact_loss_period: int = 20
    seed: int = 0


def _speckle_field(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Complex speckle: circular Gaussian scatterers blurred by a PSF elongated laterally."""
    noise = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    blurred = ndimage.gaussian_filter(noise.real, (0.8, 1.6)) + 1j * ndimage.gaussian_filter(noise.imag, (0.8, 1.6))
    return blurred / np.sqrt(np.mean(np.abs(blurred) ** 2))


def _echogenicity(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Tissue echogenicity: skin/fat/gland layers, slow texture, a few bright fibrous streaks."""
    h, w = shape
    depth = np.linspace(0.0, 1.0, h)[:, None]
    layers = 0.9 + 0.5 * np.exp(-((depth - 0.04) / 0.02) ** 2) - 0.25 * ((depth > 0.15) & (depth < 0.35))
    texture = ndimage.gaussian_filter(rng.standard_normal(shape), (12.0, 20.0))
    texture /= np.abs(texture).max() + 1e-12
    streaks = ndimage.gaussian_filter((rng.random(shape) > 0.9994).astype(float), (1.5, 14.0))
    streaks /= streaks.max() + 1e-12
    return np.clip(layers * (1.0 + 0.35 * texture) + 1.2 * streaks, 0.05, None)


def bmode_stream(n_frames: int, spec: StreamSpec = StreamSpec()) -> Iterator[np.ndarray]:
    """Yield n_frames uint8 images (spec.height x spec.width) of a probe sliding laterally.

    Args:
        n_frames: the number of frames (>= 0).
        spec: the frame size, motion, speckle decorrelation, attenuation and contact loss.

    Returns:
        An iterator of uint8 frames (height, width).

    Raises:
        ValueError: a negative count, frames under 8 x 8 or a decorrelation outside [0, 1).
    """
    if n_frames < 0:
        raise ValueError(f"n_frames must be >= 0, got {n_frames}")
    if spec.height < 8 or spec.width < 8:
        raise ValueError(f"frames must be at least 8 x 8, got {spec.height} x {spec.width}")
    if not 0.0 <= spec.decorrelation < 1.0:
        raise ValueError(f"decorrelation must be in [0, 1), got {spec.decorrelation}")
    rng = np.random.default_rng(spec.seed)
    h, w = spec.height, spec.width
    margin = int(np.ceil(abs(spec.depth_drift_px))) + 2
    field_shape = (h + 2 * margin, w + int(np.ceil(abs(spec.shift_px_per_frame) * n_frames)) + 2 * margin)
    tissue = _echogenicity(rng, field_shape)
    speckle = _speckle_field(rng, field_shape)
    fy, fx = np.mgrid[0 : field_shape[0], 0 : field_shape[1]].astype(float)
    # Seroma: an ellipse in the tissue field, ahead of the start so the probe slides onto it.
    cy, cx = 0.55 * field_shape[0], margin + 0.75 * w
    ry, rx = 0.16 * h, 0.2 * w
    blob = ((fy - cy) / ry) ** 2 + ((fx - cx) / rx) ** 2
    inside = 1.0 / (1.0 + np.exp((blob - 1.0) * 12.0))
    below = np.clip((fy - cy) / ry, 0.0, None) * (np.abs(fx - cx) < rx) * (1.0 - inside)
    tissue = tissue * (1.0 - 0.97 * inside) * (1.0 + 0.35 * np.minimum(below, 1.5))
    depth = np.linspace(0.0, 1.0, h)[:, None]
    attenuation = np.exp(-spec.attenuation_np * depth)
    for t in range(n_frames):
        if spec.decorrelation > 0.0:
            fresh = _speckle_field(rng, field_shape)
            speckle = np.sqrt(1.0 - spec.decorrelation) * speckle + np.sqrt(spec.decorrelation) * fresh
        x0 = margin + spec.shift_px_per_frame * t
        y0 = margin + spec.depth_drift_px * np.sin(2.0 * np.pi * t / 45.0)
        amp = ndimage.map_coordinates(
            np.abs(speckle) * tissue, [fy[:h, :w] + (y0 - 0.0), fx[:h, :w] + (x0 - 0.0)], order=1, mode="nearest"
        )
        amp = amp * attenuation
        if spec.contact_loss_period > 0:
            phase = (t % spec.contact_loss_period) / spec.contact_loss_period
            lost = int(round(0.18 * w * max(0.0, np.sin(np.pi * phase)) ** 2))
            if lost > 0:
                side = (t // spec.contact_loss_period) % 2
                cols = slice(0, lost) if side == 0 else slice(w - lost, w)
                amp[:, cols] *= 0.003
        envelope = 20.0 * np.log10(amp + 1e-3)
        db_range = 50.0
        img = np.clip((envelope + db_range - 14.0) / db_range, 0.0, 1.0)
        img = img + 0.01 * rng.standard_normal(img.shape)
        yield np.clip(img * 255.0, 0, 255).astype(np.uint8)
