"""Input checks and the reference's image preprocessing for the confidence map.

The image is a 2-D array, row = depth (row 0 at the probe face), column = lateral. It is min-max
normalised to [0, 1] exactly as the reference does, (x - min) / (ptp + eps), and multiplied by the
Beer-Lambert depth weighting 1 - exp(-alpha d), d = linspace(0, 1, H) (0 at the top row, 1 at the
bottom row), before the edge weights are taken from it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .lattice import EPS


def check_image(image: np.ndarray) -> np.ndarray:
    """Return the image as a float64 (H, W) array; ValueError if it cannot give a confidence map.

    Accepts any real 2-D array (uint8, other integers, float) with H >= 3 rows and W >= 1 columns
    and only finite values.
    """
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"confidence map needs a 2-D image, got shape {arr.shape}")
    if arr.shape[0] < 3 or arr.shape[1] < 1:
        raise ValueError(f"confidence map needs at least 3 rows and 1 column, got {arr.shape[0]} x {arr.shape[1]}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating) or arr.dtype == bool):
        raise ValueError(f"confidence map needs a real-valued image, got dtype {arr.dtype}")
    out = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(out)):
        raise ValueError("confidence map image contains NaN or infinite values")
    return out


@lru_cache(maxsize=8)
def attenuation_profile(height: int, alpha: float) -> np.ndarray:
    """1 - exp(-alpha d) for d = linspace(0, 1, height), float64 (height,) (read-only, cached).

    Args:
        height: image rows.
        alpha: depth attenuation coefficient (>= 0).

    Returns:
        The depth weighting per row (height,).
    """
    profile = 1.0 - np.exp(-alpha * np.linspace(0.0, 1.0, height, dtype=np.float64))
    profile.setflags(write=False)
    return profile


def attenuated_image(image: np.ndarray, alpha: float) -> np.ndarray:
    """Min-max normalised image times the depth weighting 1 - exp(-alpha d), float64 (H, W).

    Args:
        image: the image (H, W).
        alpha: depth attenuation coefficient (>= 0).

    Returns:
        The attenuated image (H, W), float64.
    """
    low = image.min()
    normalised = (image - low) / (np.ptp(image) + EPS)
    return normalised * attenuation_profile(image.shape[0], float(alpha))[:, None]


def check_parameters(alpha: float, beta: float, gamma: float) -> tuple[float, float, float]:
    """Validate the random-walk parameters (alpha >= 0, beta > 0, gamma >= 0, all finite).

    Args:
        alpha: depth attenuation coefficient.
        beta: random-walk edge weight coefficient.
        gamma: horizontal / diagonal edge penalty.

    Returns:
        (alpha, beta, gamma) as floats.

    Raises:
        ValueError: a parameter is not finite or out of its range.
    """
    values = (float(alpha), float(beta), float(gamma))
    if not all(np.isfinite(values)):
        raise ValueError(f"alpha, beta, gamma must be finite, got {values}")
    if values[0] < 0.0 or values[1] <= 0.0 or values[2] < 0.0:
        raise ValueError(f"need alpha >= 0, beta > 0, gamma >= 0; got alpha={alpha}, beta={beta}, gamma={gamma}")
    return values
