"""Transport and sensor faults of one topic (ROS-free): what `fault_relay_node` does to each message.

A `FaultChannel` sits on one edge of the graph (e.g. the sim's ``/us/image_raw`` -> ``/us/image``)
and, per message, drops it with probability ``drop_fraction``, holds it ``delay_s`` (s of the
caller's clock: the relay uses wall time, as a slow link would) before it goes out, and changes
its payload:

- ``garbage`` (any payload): an array becomes NaN, an image becomes random 0 / 255 pixels (a
  segmentation gone wrong: a random mask, NaN features);
- ``noise_rms_n`` / ``bias_n`` (a wrench [Fx, Fy, Fz, Mx, My, Mz], probe frame): white Gaussian noise
  of that rms on each force axis, and a constant force offset (N) -- a noisy or drifted F/T sensor.

All faults start off (`ChannelFaults()` passes every message unchanged, at once). The random draws
come from one seeded generator, so a fault's pattern repeats with its seed.
"""
from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")
MAX_DELAY_S = 2.0


@dataclass(frozen=True)
class ChannelFaults:
    """The faults of one channel (all off by default).

    Attributes:
        drop_fraction: share of messages dropped, in [0, 1].
        delay_s: every passed message goes out this long after it came in (s), in [0, MAX_DELAY_S].
        garbage: replace the payload (module docstring).
        noise_rms_n: wrench only: Gaussian noise on each force axis, rms (N), >= 0.
        bias_n: wrench only: a constant force added (3, N, probe frame).
    """

    drop_fraction: float = 0.0
    delay_s: float = 0.0
    garbage: bool = False
    noise_rms_n: float = 0.0
    bias_n: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop_fraction <= 1.0:
            raise ValueError(f"drop_fraction must be in [0, 1], got {self.drop_fraction!r}")
        if not 0.0 <= self.delay_s <= MAX_DELAY_S:
            raise ValueError(f"delay_s must be in [0, {MAX_DELAY_S}] s, got {self.delay_s!r}")
        if not (math.isfinite(self.noise_rms_n) and self.noise_rms_n >= 0.0):
            raise ValueError(f"noise_rms_n must be >= 0 N, got {self.noise_rms_n!r}")
        if len(self.bias_n) != 3 or not all(math.isfinite(b) for b in self.bias_n):
            raise ValueError(f"bias_n must be 3 finite forces (N), got {self.bias_n!r}")

    @property
    def active(self) -> bool:
        """Any fault on."""
        return self != ChannelFaults()


@dataclass(order=True)
class _Held(Generic[T]):
    due_s: float
    order: int
    item: T = field(compare=False)


class FaultChannel(Generic[T]):
    """One channel's faults applied to a stream of items (the relay's messages).

    Args:
        faults: the faults.
        seed: seeds the drops, the garbage and the noise.
    """

    def __init__(self, faults: ChannelFaults = ChannelFaults(), seed: int = 0) -> None:
        self.faults = faults
        self.rng = np.random.default_rng(seed)
        self._held: list[_Held[T]] = []
        self._order = itertools.count()
        self.received = self.dropped = self.passed = 0

    def configure(self, faults: ChannelFaults) -> None:
        """New faults from now on (items already held keep their due time)."""
        self.faults = faults

    def push(self, item: T, now_s: float) -> list[T]:
        """An item came in at ``now_s``; returns the items due now (this one too without a delay)."""
        self.received += 1
        if self.faults.drop_fraction > 0.0 and self.rng.random() < self.faults.drop_fraction:
            self.dropped += 1
            return self.due(now_s)
        heapq.heappush(self._held, _Held(now_s + self.faults.delay_s, next(self._order), item))
        return self.due(now_s)

    def due(self, now_s: float) -> list[T]:
        """The held items whose time has come, in arrival order."""
        out = []
        while self._held and self._held[0].due_s <= now_s + 1e-12:
            out.append(heapq.heappop(self._held).item)
        self.passed += len(out)
        return out

    @property
    def held(self) -> int:
        """Items waiting for their time."""
        return len(self._held)

    # ------------------------------------------------------------------ payloads
    def array(self, values: np.ndarray) -> np.ndarray:
        """A Float32MultiArray's data with the garbage fault applied."""
        values = np.asarray(values, dtype=float)
        return np.full_like(values, np.nan) if self.faults.garbage else values

    def image(self, pixels: np.ndarray) -> np.ndarray:
        """An image's pixels (uint8) with the garbage fault applied."""
        if not self.faults.garbage:
            return pixels
        return (self.rng.random(pixels.shape) < 0.5).astype(np.uint8) * np.uint8(255)

    def wrench(self, wrench: np.ndarray) -> np.ndarray:
        """A wrench [Fx, Fy, Fz, Mx, My, Mz] (N, N m) with the noise, bias and garbage faults applied."""
        out = np.array(wrench, dtype=float)
        if self.faults.garbage:
            return np.full(6, np.nan)
        out[:3] += np.asarray(self.faults.bias_n, float)
        if self.faults.noise_rms_n > 0.0:
            out[:3] += self.rng.normal(0.0, self.faults.noise_rms_n, 3)
        return out
