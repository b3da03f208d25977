"""Nested-dissection elimination order of the confidence-map lattice (fewer flops than AMD).

The unknowns form a rows x cols grid with 8-neighbour coupling (lattice.py), so a straight line of
unknowns (one row or one column) separates a rectangle into two parts that share no edge. Nested
dissection cuts the longer side of each rectangle through its middle, orders both halves first
(recursively) and the separating line last; rectangles of at most `leaf_size` unknowns are taken
row-major. On the 254 x 256 unknowns of a 256 x 256 image this gives CHOLMOD a factor of
sum(colcount^2) = 345 M against 417 M with its own AMD ordering (~10 % faster numeric
factorisation; bench/bench_confidence.py prints both).
"""

from __future__ import annotations

import numpy as np


def nested_dissection_order(rows: int, cols: int, leaf_size: int = 16) -> np.ndarray:
    """Permutation p (int64, length rows * cols): unknown p[k] (row-major index) is eliminated k-th."""
    if rows < 1 or cols < 1:
        raise ValueError(f"need a grid of at least 1 x 1 unknowns, got {rows} x {cols}")
    if leaf_size < 1:
        raise ValueError(f"leaf_size must be >= 1, got {leaf_size}")
    grid = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    parts: list[np.ndarray] = []

    def dissect(r0: int, r1: int, c0: int, c1: int) -> None:
        height, width = r1 - r0, c1 - c0
        if height <= 0 or width <= 0:
            return
        if height * width <= leaf_size or (height < 3 and width < 3):
            parts.append(grid[r0:r1, c0:c1].ravel())
        elif height >= width:
            cut = r0 + height // 2
            dissect(r0, cut, c0, c1)
            dissect(cut + 1, r1, c0, c1)
            parts.append(grid[cut, c0:c1])
        else:
            cut = c0 + width // 2
            dissect(r0, r1, c0, cut)
            dissect(r0, r1, cut + 1, c1)
            parts.append(grid[r0:r1, cut])

    dissect(0, rows, 0, cols)
    return np.concatenate(parts)
