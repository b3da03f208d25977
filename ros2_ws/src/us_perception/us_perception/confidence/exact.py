"""Exact Karamalis et al. (2012) random-walk confidence map of one B-mode image.

Reproduces MONAI's `UltrasoundConfidenceMap` (mode 'B', sink_mode 'all') to solver round-off:
8-neighbour lattice, depth weighting 1 - exp(-alpha d), edge weights exp(-beta s) + 1e-5 with the
reference's two min-max normalisations and gamma on the diagonal and horizontal edges, source =
first row (confidence 1), sink = last row (confidence 0). Conventions: lattice.py.
"""

from __future__ import annotations

import numpy as np

from .image import attenuated_image, check_image, check_parameters
from .lattice import edge_weights, lattice_pattern
from .solver import LaplacianSolver


def assemble_map(solution: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Full (H, W) map from the unknowns' solution: row 0 = 1, row H-1 = 0, clipped to [0, 1].

    Args:
        solution: the solution of the unknowns (rows 1 .. H-2), ((H-2) W,), row-major.
        shape: the image shape (H, W).

    Returns:
        The confidence map (H, W), float64.
    """
    height, width = shape
    out = np.empty(shape)
    out[0] = 1.0
    out[-1] = 0.0
    out[1:-1] = solution.reshape(height - 2, width)
    return np.clip(out, 0.0, 1.0, out=out)


def system_values(image: np.ndarray, alpha: float, beta: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower-triangle CSC values of A and the right-hand side b for a checked float64 image.

    Args:
        image: the checked float64 image (H, W).
        alpha: depth attenuation coefficient (>= 0).
        beta: random-walk edge weight coefficient (> 0).
        gamma: horizontal / diagonal edge penalty (>= 0).

    Returns:
        (values in the CSC slot order of `lattice_pattern`, b ((H-2) W,)), float64.
    """
    weights = edge_weights(attenuated_image(image, alpha), beta, gamma)
    return lattice_pattern(*image.shape).values(weights)


def confidence_map(image: np.ndarray, alpha: float = 2.0, beta: float = 90.0, gamma: float = 0.05) -> np.ndarray:
    """Confidence map in [0, 1], float64, same shape as the 2-D image (uint8 or float, H >= 3).

    Stateless: builds the solver (symbolic analysis included) for this call. For a stream of frames
    use ConfidenceMapper, which keeps it between frames.

    Args:
        image: the 2-D B-mode image (uint8 or float, at least 3 rows).
        alpha: depth attenuation coefficient (>= 0).
        beta: random-walk edge weight coefficient (> 0).
        gamma: horizontal / diagonal edge penalty (>= 0).

    Returns:
        The confidence map (H, W), float64 in [0, 1].

    Raises:
        ValueError: invalid parameters or image.
    """
    alpha, beta, gamma = check_parameters(alpha, beta, gamma)
    img = check_image(image)
    values, rhs = system_values(img, alpha, beta, gamma)
    solution = LaplacianSolver(lattice_pattern(*img.shape)).solve(values, rhs)
    return assemble_map(solution, img.shape)
