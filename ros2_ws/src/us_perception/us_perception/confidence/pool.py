"""Confidence maps of a frame stream on several workers: throughput that scales with cores.

Each frame's map is one independent sparse solve (mapper.py explains why nothing can be reused
between frames), and one factorisation runs on one core. So the way to use the second core of
the target machine is to work on two frames at once: `ConfidenceMapPool` keeps a
`ConfidenceMapper` in each of `workers` workers and hands each frame to a free one. Throughput is
~`workers` times that of one mapper (as long as there are free cores); the latency of one frame
stays that of one solve. Maps are bit-identical to those of a `ConfidenceMapper` with the same
`threads` (1 by default here: the workers already use the cores).

The workers are threads when the solver is "grid": its C kernel runs without the GIL (ctypes
releases it), as do numpy's large array operations. With "cholmod" they are processes, since
cvxopt holds the GIL while CHOLMOD factorises; those are started with "spawn" (a forked child of
a process that runs DDS or torch threads can deadlock) and ignore SIGINT: a graph is stopped by
signalling the node's whole process group, and the node closes its pool itself (a worker
interrupted mid-solve would only print a traceback).
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from .image import check_image, check_parameters
from .mapper import ConfidenceMapper

_WORKER = threading.local()  # .mapper: the worker's own ConfidenceMapper (one per thread / process)


def _start_worker(
    alpha: float,
    beta: float,
    gamma: float,
    downsample: int,
    solver: str,
    threads: int,
    image_shape: tuple[int, int] | None,
) -> None:
    _WORKER.mapper = ConfidenceMapper(alpha, beta, gamma, downsample=downsample, solver=solver, threads=threads)
    if image_shape is not None:
        _WORKER.mapper(np.zeros(image_shape))  # builds the solver for this shape now, not on the first frame


def _start_process_worker(*initargs: object) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the pool (module docstring)
    _start_worker(*initargs)  # type: ignore[arg-type]


def _map_in_worker(image: np.ndarray) -> np.ndarray:
    return _WORKER.mapper(image)


class ConfidenceMapPool:
    """Confidence maps (H, W) float64 in [0, 1] of frames, computed on `workers` threads or processes.

    `submit(image)` returns a Future; `map(frames)` yields the maps in frame order with up to
    `workers` frames in flight; calling the pool maps one image and waits (thread-safe, so `workers`
    threads calling it keep all workers busy). Use as a context manager or `close()`.

    Args:
        alpha: depth attenuation coefficient (>= 0).
        beta: random-walk edge weight coefficient (> 0).
        gamma: horizontal / diagonal edge penalty (>= 0).
        workers: the number of workers (integer >= 1).
        downsample: as for `ConfidenceMapper`.
        solver: as for `ConfidenceMapper` (grid runs on threads, cholmod on processes).
        image_shape: (H, W), if known: each worker builds its solver for that shape as it starts
            instead of on its first frame.
        threads: each worker's ConfidenceMapper(threads=...): workers x threads cores in all.

    Raises:
        ValueError: invalid parameters, workers or image shape.
    """

    def __init__(
        self,
        alpha: float = 2.0,
        beta: float = 90.0,
        gamma: float = 0.05,
        workers: int = 2,
        downsample: int = 1,
        solver: str = "auto",
        image_shape: tuple[int, int] | None = None,
        threads: int = 1,
    ) -> None:
        alpha, beta, gamma = check_parameters(alpha, beta, gamma)
        if int(workers) != workers or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers}")
        # The same checks (and the kernel build) here, not in the workers; they get the resolved solver.
        self.solver = ConfidenceMapper(alpha, beta, gamma, downsample=downsample, solver=solver,
                                       threads=threads).solver
        self.workers = int(workers)
        if image_shape is not None:
            check_image(np.zeros(image_shape))
            image_shape = (int(image_shape[0]), int(image_shape[1]))
        initargs = (alpha, beta, gamma, int(downsample), self.solver, int(threads), image_shape)
        self.backend = "thread" if self.solver == "grid" else "process"
        self._executor: Executor | None
        if self.backend == "thread":
            self._executor = ThreadPoolExecutor(self.workers, "confidence_map", _start_worker, initargs)
        else:
            self._executor = ProcessPoolExecutor(self.workers, multiprocessing.get_context("spawn"),
                                                 _start_process_worker, initargs)

    def submit(self, image: np.ndarray) -> Future:
        """Queue one frame; ValueError now (not in the Future) if it cannot give a map."""
        if self._executor is None:
            raise RuntimeError("the confidence map pool is closed")
        img = check_image(image)
        frame = np.asarray(image) if np.asarray(image).dtype == np.uint8 else img  # uint8 ships 8x smaller
        if self.backend == "thread":
            frame = frame.copy()  # the caller may reuse its buffer while the worker reads it
        try:
            return self._executor.submit(_map_in_worker, frame)
        except BrokenProcessPool as exc:
            raise RuntimeError(f"a confidence map worker process died: {exc}") from exc

    def __call__(self, image: np.ndarray) -> np.ndarray:
        return self.submit(image).result()

    def map(self, frames: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
        """Maps of `frames` in order, keeping up to `workers` frames in flight."""
        in_flight: deque[Future] = deque()
        for frame in frames:
            in_flight.append(self.submit(frame))
            if len(in_flight) >= self.workers:
                yield in_flight.popleft().result()
        while in_flight:
            yield in_flight.popleft().result()

    def close(self) -> None:
        """Stop the worker processes (waits for frames already submitted)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def __enter__(self) -> ConfidenceMapPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
