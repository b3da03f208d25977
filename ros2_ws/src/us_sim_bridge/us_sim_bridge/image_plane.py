"""Geometry of the linear-array image plane, in the ``probe`` frame.

The image is the x-z plane of the ``probe`` frame: columns run along x (lateral, the array),
rows along z (depth, the beam). Row 0 touches the probe face. Pixel (r, c) has its centre at
depth ``(r + 0.5) * row_spacing_m`` and lateral ``(c + 0.5 - width_px / 2) * col_spacing_m``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImagePlane:
    """Field of view and pixel grid of the probe (m, pixels)."""

    aperture_m: float = 0.040
    depth_m: float = 0.055
    width_px: int = 256
    height_px: int = 256

    def __post_init__(self) -> None:
        for name in ("aperture_m", "depth_m"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"ImagePlane.{name} must be a positive number of metres, got {value!r}")
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if int(value) != value or value < 8:
                raise ValueError(f"ImagePlane.{name} must be an integer >= 8, got {value!r}")

    @property
    def col_spacing_m(self) -> float:
        """Lateral size of one pixel (m)."""
        return self.aperture_m / self.width_px

    @property
    def row_spacing_m(self) -> float:
        """Depth size of one pixel (m)."""
        return self.depth_m / self.height_px

    @property
    def pixel_spacing_m(self) -> tuple[float, float]:
        """(row spacing = depth, column spacing = lateral), in metres."""
        return (self.row_spacing_m, self.col_spacing_m)

    def lateral_centres_m(self) -> np.ndarray:
        """Lateral coordinate of each column centre (m), shape (width_px,)."""
        return (np.arange(self.width_px) + 0.5 - self.width_px / 2.0) * self.col_spacing_m

    def depth_centres_m(self) -> np.ndarray:
        """Depth of each row centre (m), shape (height_px,)."""
        return (np.arange(self.height_px) + 0.5) * self.row_spacing_m
