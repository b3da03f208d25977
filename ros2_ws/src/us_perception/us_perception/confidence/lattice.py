"""The 8-neighbour lattice of the Karamalis random-walk confidence map, as index arrays.

Index conventions (used by every confidence module):

- pixel (r, c): r = row = depth (0 at the probe face), c = column = lateral; 0-based.
- unknowns: the pixels of rows 1 .. H-2 (row 0 is the source, label 1; row H-1 the sink, label 0),
  numbered row-major: u = (r - 1) * W + c.
- edges, in this fixed order (each undirected edge once, listed by its upper-left end):
  vertical (r, c)-(r+1, c); diagonal (r, c)-(r+1, c+1); anti-diagonal (r, c+1)-(r+1, c);
  horizontal (r, c)-(r, c+1). Only the vertical edges are free of the gamma penalty.

The system matrix is the Laplacian restricted to the unknowns, A = D - W_uu (D = weighted degree
over all neighbours, seeds included), and the right-hand side is the weight each unknown sends to
the source row. Its sparsity pattern depends only on (H, W), so it is built once per shape here
and only the values change per frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# float64 machine epsilon: the reference adds it to the range in its min-max normalisation.
EPS = float(np.finfo(np.float64).eps)
# Floor added to every edge weight (the reference's "10e-6").
WEIGHT_FLOOR = 1e-5


def family_shapes(height: int, width: int) -> tuple[tuple[int, int], ...]:
    """Shapes of the four edge families (vertical, diagonal, anti-diagonal, horizontal) of an H x W image.

    Entry [r, c] of a family is the edge whose upper-left end is pixel (r, c) (for the
    anti-diagonal: the edge (r, c+1)-(r+1, c)).

    Args:
        height: image rows H.
        width: image columns W.

    Returns:
        (H-1, W), (H-1, W-1), (H-1, W-1), (H, W-1).
    """
    return ((height - 1, width), (height - 1, width - 1), (height - 1, width - 1), (height, width - 1))


def family_offsets(height: int, width: int) -> np.ndarray:
    """Start of each family in the flat weight buffer (and its total length last), int64 (5,).

    Args:
        height: image rows H.
        width: image columns W.

    Returns:
        The cumulative offsets (5,), int64.
    """
    return np.cumsum([0] + [a * b for a, b in family_shapes(height, width)]).astype(np.int64)


def split_families(flat: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The four family arrays (views) of a flat weight buffer of an H x W image.

    Args:
        flat: the flat weight buffer.
        height: image rows H.
        width: image columns W.

    Returns:
        (vertical, diagonal, anti-diagonal, horizontal) views, in the shapes of `family_shapes`.
    """
    bounds = family_offsets(height, width)
    shapes = family_shapes(height, width)
    return tuple(flat[bounds[k] : bounds[k + 1]].reshape(shapes[k]) for k in range(4))  # type: ignore[return-value]


def edge_weight_buffer(image: np.ndarray, beta: float, gamma: float) -> np.ndarray:
    """Random-walk weights exp(-beta s) + 1e-5 of all edges of a (weighted) image, in one array.

    s is the reference's normalisation: differences scaled by their maximum, gamma added on the
    diagonal, anti-diagonal and horizontal edges, scaled by the new maximum (the reference
    normalises together with the zero diagonal entries of its Laplacian, so the minimum is 0 and
    min-max reduces to s / (max(s) + eps)). grid_cholesky.c's gc_edge_weights does the same
    arithmetic in C for the fast mode.

    Args:
        image: the (attenuated) image (H, W), float64.
        beta: random-walk edge weight coefficient (> 0).
        gamma: horizontal / diagonal edge penalty (>= 0).

    Returns:
        The four families back to back (vertical, diagonal, anti-diagonal, horizontal; each
        row-major in the shapes of `family_shapes`), float64.
    """
    h, w = image.shape
    bounds = family_offsets(h, w)
    flat = np.empty(int(bounds[-1]))  # worked on in place
    vertical, diagonal, anti, horizontal = split_families(flat, h, w)
    np.subtract(image[1:, :], image[:-1, :], out=vertical)  # intensity differences along each edge
    np.subtract(image[1:, 1:], image[:-1, :-1], out=diagonal)
    np.subtract(image[1:, :-1], image[:-1, 1:], out=anti)
    np.subtract(image[:, 1:], image[:, :-1], out=horizontal)
    np.abs(flat, out=flat)
    first_max = float(flat.max()) if flat.size else 0.0
    flat /= first_max + EPS
    flat[bounds[1] :] += gamma  # diagonal, anti-diagonal and horizontal edges
    second_max = max(0.0, float(flat.max())) if flat.size else 0.0
    flat *= -beta / (second_max + EPS)
    np.exp(flat, out=flat)
    flat += WEIGHT_FLOOR
    return flat


def edge_weights(
    image: np.ndarray, beta: float, gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """edge_weight_buffer split into its four family arrays (vertical, diagonal, anti, horizontal).

    Args:
        image: the (attenuated) image (H, W), float64.
        beta: random-walk edge weight coefficient (> 0).
        gamma: horizontal / diagonal edge penalty (>= 0).

    Returns:
        The four family arrays (views of one buffer).
    """
    return split_families(edge_weight_buffer(image, beta, gamma), *image.shape)


def incident_edges(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(unknown, edge) pairs: every edge at every unknown pixel, seeds' edges included.

    The weighted degree of unknown u (the diagonal of A) is the sum of the weights of its pairs.

    Args:
        height: image rows H.
        width: image columns W.

    Returns:
        (unknown, edge) int64 arrays of equal length; ``edge`` indexes the flat weight buffer.
    """
    offsets = family_offsets(height, width)
    rr, cc = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    unknown = (rr - 1) * width + cc
    pairs_u, pairs_e = [], []
    # (family, shape of the family, pixel offsets of its two ends from the edge's [r, c])
    ends = [(0, (0, 0), (1, 0)), (1, (0, 0), (1, 1)), (2, (0, 1), (1, 0)), (3, (0, 0), (0, 1))]
    for family, first, second in ends:
        fh, fw = family_shapes(height, width)[family]
        er, ec = np.meshgrid(np.arange(fh), np.arange(fw), indexing="ij")
        edge = offsets[family] + er * fw + ec
        for dr, dc in (first, second):
            pr, pc = er + dr, ec + dc
            inside = (pr >= 1) & (pr <= height - 2)
            pairs_u.append(unknown[pr[inside], pc[inside]])
            pairs_e.append(edge[inside])
    return np.concatenate(pairs_u).astype(np.int64), np.concatenate(pairs_e).astype(np.int64)


def inner_edges(height: int, width: int) -> list[np.ndarray]:
    """Per family, the flat-buffer indices of the edges between two unknowns (the order of offdiag_slot).

    Args:
        height: image rows H.
        width: image columns W.

    Returns:
        Four int64 index arrays, one per family.
    """
    offsets = family_offsets(height, width)
    # Rows 1 .. fh-2 of each family (the slices family[1:-1] of LatticePattern.values).
    return [offsets[k] + fw + np.arange(max(fh - 2, 0) * fw, dtype=np.int64)
            for k, (fh, fw) in enumerate(family_shapes(height, width))]


def weighted_degree(weights: tuple[np.ndarray, ...], shape: tuple[int, int]) -> np.ndarray:
    """Sum of the weights of all edges at each pixel, shape (H, W).

    Args:
        weights: the four family arrays (vertical, diagonal, anti-diagonal, horizontal).
        shape: the image shape (H, W).

    Returns:
        The weighted degree per pixel (H, W).
    """
    vertical, diagonal, anti, horizontal = weights
    deg = np.zeros(shape)
    deg[1:, :] += vertical
    deg[:-1, :] += vertical
    deg[1:, 1:] += diagonal
    deg[:-1, :-1] += diagonal
    deg[1:, :-1] += anti
    deg[:-1, 1:] += anti
    deg[:, 1:] += horizontal
    deg[:, :-1] += horizontal
    return deg


def system_rhs(weights: tuple[np.ndarray, ...], height: int, width: int) -> np.ndarray:
    """Right-hand side b: each unknown's weight to the source row (only image row 1 has any).

    Args:
        weights: the four family arrays (vertical, diagonal, anti-diagonal, horizontal).
        height: image rows H.
        width: image columns W.

    Returns:
        b ((H-2) W,), float64.
    """
    vertical, diagonal, anti, _ = weights
    rhs = np.zeros((height - 2) * width)
    rhs[:width] = vertical[0]
    if width > 1:
        rhs[1:width] += diagonal[0]
        rhs[: width - 1] += anti[0]
    return rhs


@dataclass(frozen=True)
class LatticePattern:
    """Lower-triangular CSC pattern of A for one image shape, and where each weight goes in it.

    `rows`, `cols`: CSC-ordered (column-major, rows sorted) coordinates of the lower triangle.
    `diag_slot[u]`: position of A[u, u] in the value array.
    `offdiag_slot[family]`: positions of the edges of that family (vertical, diagonal, anti,
    horizontal) whose both ends are unknowns, in the order of the weight slice `family[1:-1]`.
    """

    height: int
    width: int
    rows: np.ndarray
    cols: np.ndarray
    diag_slot: np.ndarray
    offdiag_slot: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    @property
    def n_unknowns(self) -> int:
        """Number of unknown pixels, (H - 2) * W."""
        return (self.height - 2) * self.width

    def values(self, weights: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
        """CSC value array of the lower triangle of A, and the right-hand side b (both float64)."""
        h, w = self.height, self.width
        vertical, diagonal, anti, horizontal = weights
        vals = np.empty(self.rows.size)
        vals[self.diag_slot] = weighted_degree(weights, (h, w))[1:-1].ravel()
        # Off-diagonals between two unknowns: both ends in image rows 1 .. H-2.
        vals[self.offdiag_slot[0]] = -vertical[1:-1].ravel()
        vals[self.offdiag_slot[1]] = -diagonal[1:-1].ravel()
        vals[self.offdiag_slot[2]] = -anti[1:-1].ravel()
        vals[self.offdiag_slot[3]] = -horizontal[1:-1].ravel()
        return vals, system_rhs(weights, h, w)


def _inner_edge_ends(h: int, w: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Unknown indices of the two ends of the edges between two unknowns, per family.

    Same order as the weight slices `family[1:-1]` (image rows 1 .. H-2 as upper ends).
    """
    grid = np.arange((h - 2) * w).reshape(h - 2, w)  # unknown index of image rows 1 .. H-2
    return [
        (grid[:-1, :].ravel(), grid[1:, :].ravel()),  # vertical
        (grid[:-1, :-1].ravel(), grid[1:, 1:].ravel()),  # diagonal
        (grid[:-1, 1:].ravel(), grid[1:, :-1].ravel()),  # anti-diagonal
        (grid[:, :-1].ravel(), grid[:, 1:].ravel()),  # horizontal
    ]


@lru_cache(maxsize=8)
def lattice_pattern(height: int, width: int) -> LatticePattern:
    """Build (and cache per shape) the CSC pattern of A for an H x W image.

    Args:
        height: image rows H (>= 3).
        width: image columns W (>= 1).

    Returns:
        The lower-triangle pattern (rows, columns, and the slots of the diagonal and each family).

    Raises:
        ValueError: fewer than 3 rows or 1 column.
    """
    if height < 3 or width < 1:
        raise ValueError(f"the confidence map needs an image of at least 3 rows and 1 column, got {height} x {width}")
    n = (height - 2) * width
    ends = _inner_edge_ends(height, width)
    # Lower triangle: (row, col) = (larger index, smaller index).
    row_parts = [np.arange(n)] + [np.maximum(a, b) for a, b in ends]
    col_parts = [np.arange(n)] + [np.minimum(a, b) for a, b in ends]
    rows = np.concatenate(row_parts)
    cols = np.concatenate(col_parts)
    order = np.lexsort((rows, cols))  # column-major, rows ascending within a column
    slot = np.empty_like(order)
    slot[order] = np.arange(order.size)
    sizes = np.cumsum([0] + [p.size for p in row_parts])
    parts = [slot[sizes[k] : sizes[k + 1]] for k in range(len(row_parts))]
    rows, cols = rows[order], cols[order]
    for arr in (rows, cols, *parts):
        arr.setflags(write=False)
    return LatticePattern(
        height=height,
        width=width,
        rows=rows,
        cols=cols,
        diag_slot=parts[0],
        offdiag_slot=(parts[1], parts[2], parts[3], parts[4]),
    )
