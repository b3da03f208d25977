"""Confidence maps for a stream of frames: the fast mode.

Why a direct solve every frame (measured; bench/bench_confidence.py prints the figures): with the
default beta = 90 the map reacts to pixel-level noise (1 % additive noise on a still probe moves
it by ~0.08, a 1 px probe step by ~0.13-0.2), so the system matrix changes everywhere between
frames. A previous frame's Cholesky factor is then a useless preconditioner (PCG warm-started from
the previous map stays at ~0.2 max error after 10 iterations), and vertical-line / strip
block-Jacobi and AMG (Ruge-Stuben, smoothed aggregation) preconditioned CG need 60 to 300
iterations for 1e-3. Only a factorisation of the current matrix meets the 1e-3 target, so the fast
mode keeps everything that does not depend on the pixel values and redoes only the numeric
factorisation and the solve:

- the lattice pattern, its value slots (index arrays) and the CHOLMOD symbolic analysis are built
  once per image shape and reused (saves the ~45 ms analysis of every stateless call);
- the matrix values are written in place into the existing sparse matrix;
- a frame identical to the previous one returns the previous map without solving.

At 256 x 256 on an idle 2-core machine that is ~75 ms numeric factorisation + ~10 ms solve +
~7 ms weights and assembly per frame (about 11 frames/s, ~10x MONAI); 128 x 128 runs at ~30
frames/s. `downsample` > 1 trades accuracy for speed (the map of the block-averaged image,
bilinearly upsampled): it is a different map, off the exact one by ~0.25 (max) / ~0.03 (mean)
at downsample 2 on speckled images, so it does not meet the 1e-3 target.
"""

from __future__ import annotations

import cv2
import numpy as np

from .exact import assemble_map, system_values
from .image import check_image, check_parameters
from .lattice import lattice_pattern
from .solver import LaplacianSolver


class ConfidenceMapper:
    """Callable image (H, W) -> confidence map (H, W) float64 in [0, 1], keeping state between frames.

    With downsample == 1 the result equals `confidence_map` to solver round-off (~1e-10).
    Not thread-safe: use one mapper per thread.
    """

    def __init__(self, alpha: float = 2.0, beta: float = 90.0, gamma: float = 0.05, downsample: int = 1) -> None:
        self.alpha, self.beta, self.gamma = check_parameters(alpha, beta, gamma)
        if int(downsample) != downsample or downsample < 1:
            raise ValueError(f"downsample must be an integer >= 1, got {downsample}")
        self.downsample = int(downsample)
        self._solver: LaplacianSolver | None = None
        self._last_input: np.ndarray | None = None
        self._last_map: np.ndarray | None = None
        self.solves = 0
        self.reuses = 0

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = check_image(image)
        if self._last_input is not None and self._last_input.shape == img.shape and np.array_equal(self._last_input, img):
            self.reuses += 1
            return self._last_map.copy()  # type: ignore[union-attr]
        result = self._solve(img) if self.downsample == 1 else self._downsampled(img)
        self._last_input = img.copy()
        self._last_map = result
        return result.copy()

    def _solve(self, img: np.ndarray) -> np.ndarray:
        pattern = lattice_pattern(*img.shape)
        if self._solver is None or self._solver.pattern is not pattern:
            self._solver = LaplacianSolver(pattern)
        values, rhs = system_values(img, self.alpha, self.beta, self.gamma)
        self.solves += 1
        return assemble_map(self._solver.solve(values, rhs), img.shape)

    def _downsampled(self, img: np.ndarray) -> np.ndarray:
        height, width = img.shape
        small_shape = (height // self.downsample, max(width // self.downsample, 1))
        if small_shape[0] < 3:
            raise ValueError(f"downsample {self.downsample} leaves fewer than 3 rows of a {height}-row image")
        small = cv2.resize(img, (small_shape[1], small_shape[0]), interpolation=cv2.INTER_AREA)
        coarse = self._solve(small)
        return np.clip(cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR), 0.0, 1.0)
