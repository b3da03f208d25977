"""Seroma features from a segmentation mask: largest connected component, area, centroid.

Probe-frame conventions (image row = depth, column = lateral, 0-based):
- pixel (r, c) covers depth [r, r + 1) * dy and its centre is at depth (r + 0.5) * dy, measured
  from the top row (the probe face), positive into tissue;
- its centre is at lateral (c + 0.5 - W / 2) * dx along the array (probe x axis): 0 at the image
  centre line, positive to the right (increasing column);
- dy = row (depth) spacing, dx = column (lateral) spacing, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FEATURE_ORDER = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "visible")


@dataclass(frozen=True)
class MaskFeatures:
    """Features of the largest component; all 0 (and visible False) for an empty mask."""

    area_m2: float
    centroid_lateral_m: float
    centroid_depth_m: float
    visible: bool

    def as_array(self) -> np.ndarray:
        """float64 [area_m2, centroid_lateral_m, centroid_depth_m, visible (1.0 / 0.0)] (topic order)."""
        return np.array([self.area_m2, self.centroid_lateral_m, self.centroid_depth_m, 1.0 if self.visible else 0.0])


def pixel_spacing(pixel_spacing_m: float | tuple[float, float] | np.ndarray) -> tuple[float, float]:
    """(row spacing dy, column spacing dx) in m from a scalar or a 2-sequence; ValueError if not > 0."""
    spacing = np.asarray(pixel_spacing_m, dtype=np.float64).ravel()
    if spacing.size == 1:
        spacing = np.repeat(spacing, 2)
    if spacing.size != 2 or not np.all(np.isfinite(spacing)) or np.any(spacing <= 0.0):
        raise ValueError(f"pixel_spacing_m must be a positive scalar or (row_m, col_m), got {pixel_spacing_m!r}")
    return float(spacing[0]), float(spacing[1])


def _binary(mask: np.ndarray) -> np.ndarray:
    arr = np.asarray(mask)
    if arr.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {arr.shape}")
    if arr.dtype == bool:
        return arr
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"mask must be boolean or numeric, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
        raise ValueError("mask contains NaN or infinite values")
    return arr != 0


def largest_component(mask: np.ndarray) -> np.ndarray:
    """Boolean mask of the largest 8-connected component (the lowest label wins a tie); all False if empty."""
    binary = _binary(mask)
    if binary.size == 0 or not binary.any():
        return np.zeros(binary.shape, dtype=bool)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary.astype(np.uint8), connectivity=8)
    biggest = 1 + int(np.argmax(stats[1:count, cv2.CC_STAT_AREA]))
    return labels == biggest


def mask_features(mask: np.ndarray, pixel_spacing_m: float | tuple[float, float] | np.ndarray) -> MaskFeatures:
    """Area (m^2) and probe-frame centroid (m) of the mask's largest 8-connected component.

    Conventions in the module docstring.

    Args:
        mask: 2-D bool or numeric (nonzero = seroma).
        pixel_spacing_m: scalar or (row_spacing_depth, col_spacing_lateral) (m).

    Returns:
        The area, centroid (lateral, depth) and visibility; zeros and not visible for an empty mask.
    """
    dy, dx = pixel_spacing(pixel_spacing_m)
    component = largest_component(mask)
    rows, cols = np.nonzero(component)
    if rows.size == 0:
        return MaskFeatures(area_m2=0.0, centroid_lateral_m=0.0, centroid_depth_m=0.0, visible=False)
    width = component.shape[1]
    return MaskFeatures(
        area_m2=float(rows.size * dy * dx),
        centroid_lateral_m=float((cols.mean() + 0.5 - width / 2.0) * dx),
        centroid_depth_m=float((rows.mean() + 0.5) * dy),
        visible=True,
    )
