"""Confidence maps of a live frame stream (ROS-free): newest frame first, results in arrival order.

`ConfidenceStream` is what ``confidence_node`` runs between its subscription and its publishers:

- a one-frame mailbox: `submit` puts a frame in it, replacing one no worker has taken yet, so a
  slow solve never builds a backlog (the newest frame wins);
- ``workers`` threads take frames from it and map them with the mapper the `MapperSettings`
  build (one `ConfidenceMapper`, or a `ConfidenceMapPool` of ``workers`` workers so that that many
  frames are solved at once);
- results go to ``publish`` in arrival order: a map of a frame that came before one already handed
  on is dropped (with several workers a later frame can finish first). Arrival, not the frame's
  key (stamp), orders them: one frame stamped far in the future (a bad clock, a replayed bag
  starting over) must not hold back every frame after it;
- `when_idle` runs a callback once no frame is in work (at once when none is): a node's report about
  a frame it does not map (the sim's lockstep) then never overtakes a map still being solved;
- `reconfigure` swaps in a mapper for new settings; the old one is closed once the frames
  already on it are done. A frame that cannot be mapped goes to ``on_error`` and is dropped.

`SPECS` are the node's parameters; `MapperSettings.from_values` turns them into settings.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from us_common.parameters import ParameterSpec

from .exact import confidence_map
from .grid_cholesky import kernel_available
from .image import check_parameters
from .mapper import SOLVERS, ConfidenceMapper
from .pool import ConfidenceMapPool

MODES = ("fast", "exact")
WORKER_POLL_S = 0.1

SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("alpha", 2.0, "depth attenuation coefficient of 1 - exp(-alpha d)", "", 0.0, 20.0, dynamic=True),
    ParameterSpec("beta", 90.0, "edge weight sensitivity, w = exp(-beta s) + 1e-5", "", 0.1, 1000.0, dynamic=True),
    ParameterSpec("gamma", 0.05, "penalty added to horizontal and diagonal edges", "", 0.0, 1.0, dynamic=True),
    ParameterSpec("mode", "fast", "fast (state kept between frames) | exact (stateless)", choices=MODES, dynamic=True),
    ParameterSpec("downsample", 1, "fast mode: solve on the image shrunk by this factor (1 = exact resolution)",
                  "", 1, 8, dynamic=True),
    ParameterSpec("solver", "auto", "fast mode solver: auto (grid if its C kernel builds, else cholmod) | grid | "
                  "cholmod", choices=SOLVERS, dynamic=True),
    ParameterSpec("threads", 1, "fast mode, grid solver: cores one frame's solve uses (the two image halves at once)",
                  "", 1, 2, dynamic=True),
    ParameterSpec("workers", 1, "fast mode: frames solved at once, each in its own worker (1 = one mapper)",
                  "", 1, 8),
)

Mapper = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class MapperSettings:
    """What the node's parameters ask for (see `SPECS`)."""

    alpha: float
    beta: float
    gamma: float
    mode: str
    downsample: int
    solver: str = "auto"
    workers: int = 1
    threads: int = 1

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> "MapperSettings":
        """Settings from {parameter name: value} (every name of `SPECS`)."""
        return cls(alpha=float(values["alpha"]), beta=float(values["beta"]), gamma=float(values["gamma"]),
                   mode=str(values["mode"]), downsample=int(values["downsample"]), solver=str(values["solver"]),
                   workers=int(values["workers"]), threads=int(values["threads"]))

    def check(self) -> None:
        """Raise ValueError if `build` would refuse these settings; builds nothing.

        Raises:
            ValueError: an unknown mode or solver, random-walk parameters out of their domain,
                downsample < 1, threads not 1 or 2, workers < 1, or solver 'grid' without its C kernel.
        """
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got '{self.mode}'")
        check_parameters(self.alpha, self.beta, self.gamma)
        if self.mode == "exact":
            return
        if self.downsample < 1:
            raise ValueError(f"downsample must be an integer >= 1, got {self.downsample}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got '{self.solver}'")
        if self.threads not in (1, 2):
            raise ValueError(f"threads must be 1 or 2, got {self.threads}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.solver == "grid" and not kernel_available():
            raise ValueError("solver 'grid' needs its C kernel, which could not be built (see grid_cholesky.py)")

    def build(self) -> Mapper:
        """The image -> map callable for these settings (ValueError if they are invalid).

        Thread-safe when workers > 1 (a ConfidenceMapPool); close it with `close_mapper`.
        """
        self.check()
        if self.mode == "exact":
            return lambda image: confidence_map(image, self.alpha, self.beta, self.gamma)
        if self.workers > 1:
            return ConfidenceMapPool(self.alpha, self.beta, self.gamma, workers=self.workers,
                                     downsample=self.downsample, solver=self.solver, threads=self.threads)
        return ConfidenceMapper(self.alpha, self.beta, self.gamma, downsample=self.downsample, solver=self.solver,
                                threads=self.threads)


def close_mapper(compute: Mapper) -> None:
    """Stop the workers of a pooled mapper (nothing to do for mappers without ``close``)."""
    close = getattr(compute, "close", None)
    if close is not None:
        close()


class _InUse:
    """A mapper and the number of workers mapping a frame on it."""

    def __init__(self, compute: Mapper) -> None:
        self.compute = compute
        self.users = 0
        self.retired = False


class ConfidenceStream:
    """Maps the newest frame of a stream on worker threads.

    Workers always take the newest frame: frames that arrive while they are busy replace each other
    (no backlog), and a map older than one already handed on is dropped, so keys only increase; a
    frame that cannot be mapped goes to ``on_error`` and is counted in ``dropped``.

    Args:
        settings: the mapper to start with (its ``workers`` also fixes the number of threads).
        publish: called with (key, frame tag, map) for each map, in increasing key order, one at a
            time; ``key`` orders frames (e.g. the stamp), ``tag`` is handed back untouched.
        on_error: called with a message for each frame that could not be mapped.
        build: makes the mapper of a `MapperSettings` (default `MapperSettings.build`).

    Raises:
        ValueError: invalid settings.
    """

    def __init__(self, settings: MapperSettings, publish: Callable[[Hashable, Any, np.ndarray], None],
                 on_error: Callable[[str], None], build: Callable[[MapperSettings], Mapper] = MapperSettings.build
                 ) -> None:
        self._publish, self._on_error, self._build = publish, on_error, build
        self._lock = threading.Lock()  # the mailbox, the active mapper and the last key handed on
        self._publish_lock = threading.Lock()  # one publish at a time, in key order
        self._active = _InUse(build(settings))
        self.settings = settings
        self._mail: tuple[int, Any, Any, np.ndarray] | None = None  # (arrival, key, tag, image)
        self._arrivals = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._last_arrival = -1  # of the last frame handed on
        self._in_work = 0  # frames in the mailbox or on a worker
        self._when_idle: list[Callable[[], None]] = []  # run once _in_work is 0
        self.dropped = 0
        self._threads = [threading.Thread(target=self._work, name=f"confidence_worker_{k}", daemon=True)
                         for k in range(settings.workers)]
        for thread in self._threads:
            thread.start()

    def submit(self, key: Any, tag: Any, image: np.ndarray) -> None:
        """Put a frame in the mailbox (replacing one no worker has taken yet).

        Args:
            key: names the frame (e.g. the stamp), handed back to ``publish``.
            tag: handed back to ``publish`` untouched (e.g. the header).
            image: the frame (H, W).
        """
        with self._lock:
            self._arrivals += 1
            if self._mail is None:
                self._in_work += 1  # (a replaced frame's place goes to the new one)
            self._mail = (self._arrivals, key, tag, image)
        self._wake.set()

    def when_idle(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` once no frame is in work: now, on this thread, when none is; else on the worker
        thread, right after the last frame in work is handed on or dropped (in the order of the calls).

        Args:
            callback: takes no argument; an exception from it goes to ``on_error``.
        """
        with self._lock:
            if self._in_work:
                self._when_idle.append(callback)
                return
        self._call(callback)

    def _call(self, callback: Callable[[], None]) -> None:
        try:
            callback()
        except Exception as exc:  # noqa: BLE001 - a failing callback must not stop the worker
            self._on_error(f"a callback after the maps in work failed: {exc!r}")

    def _finished(self) -> None:
        """A frame taken from the mailbox is handed on or dropped: run the callbacks once none is in work."""
        with self._publish_lock:
            with self._lock:
                self._in_work -= 1
                callbacks, self._when_idle = (self._when_idle, []) if self._in_work == 0 else ([], self._when_idle)
            for callback in callbacks:
                self._call(callback)

    def reconfigure(self, settings: MapperSettings) -> None:
        """Map the next frames with new settings (``workers`` stays as it started).

        Raises:
            ValueError: invalid settings; the current mapper stays.
        """
        fresh = _InUse(self._build(settings))
        with self._lock:
            old, self._active = self._active, fresh
            self.settings = settings
            old.retired = True
            idle = old.users == 0
        if idle:
            close_mapper(old.compute)

    def _work(self) -> None:
        while not self._stop.is_set():
            if not self._wake.wait(WORKER_POLL_S):
                continue
            with self._lock:
                mail, self._mail = self._mail, None
                self._wake.clear()
                if mail is None:
                    continue
                active = self._active
                active.users += 1
            try:
                self._map(active.compute, *mail)
            finally:
                with self._lock:
                    active.users -= 1
                    done_with = active.retired and active.users == 0
                self._finished()
                if done_with:
                    close_mapper(active.compute)

    def _map(self, compute: Mapper, arrival: int, key: Any, tag: Any, image: np.ndarray) -> None:
        try:
            conf = compute(image)
        except ValueError as exc:
            self._drop(f"dropped a bad frame ({self.dropped + 1} so far): {exc}")
            return
        except Exception as exc:  # noqa: BLE001 - one failing frame must not stop the stream
            self._drop(f"confidence map failed on a frame ({self.dropped + 1} dropped so far): {exc!r}")
            return
        with self._publish_lock:
            if arrival < self._last_arrival:
                return  # a frame that came later was handed on already: never publish backwards
            self._last_arrival = arrival
            try:
                self._publish(key, tag, conf)
            except Exception as exc:  # noqa: BLE001 - a failing publish must not stop the worker
                self._on_error(f"publishing a confidence map failed: {exc!r}")

    def _drop(self, message: str) -> None:
        self.dropped += 1
        self._on_error(message)

    def close(self) -> None:
        """Stop the workers (each finishes the frame it is on) and close the mapper."""
        self._stop.set()
        self._wake.set()
        for thread in self._threads:
            thread.join(timeout=10.0)
        with self._lock:
            active = self._active
            active.retired = True
            idle = active.users == 0
        if idle:
            close_mapper(active.compute)
