"""Confidence maps for a stream of frames: the fast mode.

Why a direct solve every frame (measured; bench/bench_confidence.py prints the figures): with the
default beta = 90 the map reacts to pixel-level noise (1 % additive noise on a still probe moves
it by ~0.08, a 1 px probe step by ~0.13-0.2), so the system matrix changes everywhere between
frames. A previous frame's Cholesky factor is then a useless preconditioner (PCG warm-started from
the previous map stays at ~0.2 max error after 10 iterations), and vertical-line / strip
block-Jacobi, overlapping Schwarz and AMG (Ruge-Stuben, smoothed aggregation) preconditioned CG
need tens to hundreds of iterations for 1e-3: regions walled off by near-floor weights (1e-5)
leave errors of order 1 behind tiny residuals. Only a factorisation of the current matrix meets
the 1e-3 target, so the fast mode keeps everything that does not depend on the pixel values and
redoes only the numeric factorisation and the solve:

- the lattice pattern, its value slots and the solver's symbolic work are built once per image
  shape and reused;
- the solver is the lattice-specialised multifrontal Cholesky of grid_cholesky.py (~45 ms
  factorisation + ~7 ms solve at 256 x 256 on one of this machine's cores, ~25 + 4 ms with
  `threads` = 2), fed the edge weights directly, when its C kernel builds; else CHOLMOD with
  the nested-dissection order (~70 ms + ~9 ms); `solver` picks one by name;
- a frame identical to the previous one returns the previous map without solving.

ConfidenceMapPool (pool.py) runs one mapper per worker, several frames at once.
`downsample` > 1 trades accuracy for speed (the map of the block-averaged image, bilinearly
upsampled): it is a different map, off the exact one by ~0.25 (max) / ~0.03 (mean) at
downsample 2 on speckled images, so it does not meet the 1e-3 target.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from .exact import assemble_map, system_values
from .image import check_image, check_parameters
from .grid_cholesky import GridCholesky, kernel_available
from .lattice import lattice_pattern, split_families, system_rhs
from .solver import LaplacianSolver

SOLVERS = ("auto", "grid", "cholmod")


class ConfidenceMapper:
    """Callable image (H, W) -> confidence map (H, W) float64 in [0, 1], keeping state between frames.

    With downsample == 1 the result equals `confidence_map` to solver round-off (~1e-10). Not
    thread-safe: use one mapper per thread.

    Args:
        alpha: depth attenuation coefficient (>= 0).
        beta: random-walk edge weight coefficient (> 0).
        gamma: horizontal / diagonal edge penalty (>= 0).
        downsample: integer block-averaging factor (1: exact resolution; > 1: the map of the
            block-averaged image, bilinearly upsampled).
        solver: "grid" (grid_cholesky.py), "cholmod", or "auto" (grid if it builds, else cholmod).
        threads: 1 or 2 cores the grid solver uses for one frame (the two image halves at once);
            None (default) takes 2 when this process may run on at least 2 cores. CHOLMOD always
            uses one.

    Raises:
        ValueError: invalid parameters, downsample, solver or threads.
        RuntimeError: solver "grid" and its C kernel cannot be built.
    """

    def __init__(
        self,
        alpha: float = 2.0,
        beta: float = 90.0,
        gamma: float = 0.05,
        downsample: int = 1,
        solver: str = "auto",
        threads: int | None = None,
    ) -> None:
        self.alpha, self.beta, self.gamma = check_parameters(alpha, beta, gamma)
        if int(downsample) != downsample or downsample < 1:
            raise ValueError(f"downsample must be an integer >= 1, got {downsample}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got '{solver}'")
        if threads is None:
            threads = 2 if len(os.sched_getaffinity(0)) >= 2 else 1
        if threads not in (1, 2):
            raise ValueError(f"threads must be 1, 2 or None, got {threads}")
        if solver == "grid" and not kernel_available():
            raise RuntimeError("solver 'grid' needs its C kernel, which could not be built (see grid_cholesky.py)")
        self.downsample, self.threads = int(downsample), int(threads)
        self.solver = "grid" if solver == "grid" or (solver == "auto" and kernel_available()) else "cholmod"
        self._solver: GridCholesky | LaplacianSolver | None = None
        self._last_input: np.ndarray | None = None
        self._last_map: np.ndarray | None = None
        self.solves = 0
        self.reuses = 0

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = check_image(image)
        last = self._last_input
        if last is not None and last.shape == img.shape and np.array_equal(last, img):
            self.reuses += 1
            return self._last_map.copy()  # type: ignore[union-attr]
        result = self._solve(img) if self.downsample == 1 else self._downsampled(img)
        self._last_input = img.copy()
        self._last_map = result
        return result.copy()

    def _solve(self, img: np.ndarray) -> np.ndarray:
        pattern = lattice_pattern(*img.shape)
        if self._solver is None or self._solver.pattern is not pattern:
            self._solver = (GridCholesky(pattern, threads=self.threads) if self.solver == "grid"
                            else LaplacianSolver(pattern))
        self.solves += 1
        if isinstance(self._solver, GridCholesky):
            weights = self._solver.edge_weights(img, self.alpha, self.beta, self.gamma)  # on its threads
            rhs = system_rhs(split_families(weights, *img.shape), *img.shape)
            return assemble_map(self._solver.solve(weights, rhs), img.shape)
        values, rhs = system_values(img, self.alpha, self.beta, self.gamma)
        return assemble_map(self._solver.solve(values, rhs), img.shape)

    def _downsampled(self, img: np.ndarray) -> np.ndarray:
        height, width = img.shape
        small_shape = (height // self.downsample, max(width // self.downsample, 1))
        if small_shape[0] < 3:
            raise ValueError(f"downsample {self.downsample} leaves fewer than 3 rows of a {height}-row image")
        small = cv2.resize(img, (small_shape[1], small_shape[0]), interpolation=cv2.INTER_AREA)
        coarse = self._solve(small)
        return np.clip(cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR), 0.0, 1.0)
