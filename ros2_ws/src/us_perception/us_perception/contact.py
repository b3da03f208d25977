"""Acoustic contact along the array: how much of each edge of the face is not coupled.

A column of a B-mode image whose element does not touch the skin (the face rolled off the
surface, a gel gap) returns no echo: it is black from the face down, without the bright skin line
and the speckle of the tissue below it. The Karamalis confidence map does not show this sharply
(in a uniformly black column the random walk decays linearly, as in uniform tissue), so the
contact is read from the image's near field directly:

- the near field is the band of rows ``near_field`` (fractions of the image height, below the
  lens ring-down and above the deeper anatomy: 2-12 % is 1.1-6.6 mm of our 55 mm image);
- a column is *coupled* when its mean near-field intensity is at least ``relative_threshold``
  times a robust bright reference (the ``reference_percentile`` of the column means);
- ``uncoupled_left`` / ``uncoupled_right`` are the fractions of the array's columns, counted from
  the left (-x, column 0) and the right (+x) edge, up to the first coupled column. A gap inside
  the array does not count: only the edges tell which way the face is rolled off the surface.

Both are 1 for an image without any coupled column, 0 in full contact.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CONTACT_ORDER = ("uncoupled_left", "uncoupled_right")


@dataclass(frozen=True)
class ContactExtent:
    """The uncoupled share of the array at each edge (fractions of the columns, in [0, 1])."""

    uncoupled_left: float
    uncoupled_right: float

    @property
    def imbalance(self) -> float:
        """uncoupled_left - uncoupled_right: > 0 when the face is rolled off on its left (-x) side."""
        return self.uncoupled_left - self.uncoupled_right

    def as_array(self) -> np.ndarray:
        """float64 [uncoupled_left, uncoupled_right] (the order of `CONTACT_ORDER`)."""
        return np.array([self.uncoupled_left, self.uncoupled_right])


@dataclass(frozen=True)
class ContactSettings:
    """How columns are judged (fractions of the image height, of the reference, a percentile)."""

    near_field: tuple[float, float] = (0.02, 0.12)
    relative_threshold: float = 0.3
    reference_percentile: float = 90.0

    def __post_init__(self) -> None:
        lo, hi = self.near_field
        if not (0.0 <= lo < hi <= 1.0 and 0.0 < self.relative_threshold < 1.0
                and 0.0 < self.reference_percentile <= 100.0):
            raise ValueError(f"invalid ContactSettings {self}")


def coupled_columns(image: np.ndarray, settings: ContactSettings = ContactSettings()) -> np.ndarray:
    """Per column (W,), whether its element is acoustically coupled (module docstring).

    Args:
        image: (H, W) B-mode image, any non-negative intensity scale (uint8 or float).
        settings: the near-field band and the thresholds.

    Raises:
        ValueError: not a non-empty 2-D finite image.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"image must be a non-empty 2-D array, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise ValueError("image contains NaN or infinite values")
    height = img.shape[0]
    lo = min(int(round(settings.near_field[0] * height)), height - 1)
    hi = max(int(round(settings.near_field[1] * height)), lo + 1)
    means = img[lo:hi].mean(axis=0)
    reference = float(np.percentile(means, settings.reference_percentile))
    if reference <= 0.0:
        return np.zeros(img.shape[1], dtype=bool)
    return means >= settings.relative_threshold * reference


def contact_extent(coupled: np.ndarray) -> ContactExtent:
    """The uncoupled share at each edge from a per-column coupled mask (W,) (bool or coupling >= 0.5)."""
    mask = np.asarray(coupled)
    mask = mask.astype(bool) if mask.dtype == bool else mask >= 0.5
    width = mask.size
    if width == 0:
        raise ValueError("no columns")
    if not mask.any():
        return ContactExtent(1.0, 1.0)
    first = int(np.argmax(mask))
    last = int(np.argmax(mask[::-1]))
    return ContactExtent(first / width, last / width)


def image_contact(image: np.ndarray, settings: ContactSettings = ContactSettings()) -> ContactExtent:
    """`contact_extent` of a B-mode image's `coupled_columns`."""
    return contact_extent(coupled_columns(image, settings))
