"""Which frames of a stream to process at a capped rate (ROS-free), by the frames' own stamps.

`FrameRateCap` takes the first frame and then each frame at least one period (``1 / max_rate_hz``)
after the last one taken, with ``STAMP_TOLERANCE_S`` of slack so that a 30 Hz stream capped at
10 Hz takes every third frame although its stamps are rounded to the nanosecond. Stamps, not
arrival times, decide: in the sim's lockstep the same frames are taken however slow the machine is.
A stamp before the last one taken (a reset or a replayed bag starting over) starts the count afresh.
"""
from __future__ import annotations

STAMP_TOLERANCE_S = 0.002  # far below any frame period, far above the stamps' rounding


class FrameRateCap:
    """Decides per frame stamp whether to process the frame.

    Args:
        max_rate_hz: frames per second of stamp time at most; 0 takes every frame.

    Raises:
        ValueError: a negative or non-finite rate.
    """

    def __init__(self, max_rate_hz: float = 0.0) -> None:
        self._last_s: float | None = None
        self.max_rate_hz = max_rate_hz

    @property
    def max_rate_hz(self) -> float:
        """The cap (Hz; 0: none)."""
        return self._rate_hz

    @max_rate_hz.setter
    def max_rate_hz(self, rate_hz: float) -> None:
        rate_hz = float(rate_hz)
        if not rate_hz >= 0.0 or rate_hz == float("inf"):
            raise ValueError(f"max_rate_hz must be finite and >= 0, got {rate_hz}")
        self._rate_hz = rate_hz

    def take(self, stamp_s: float) -> bool:
        """True if the frame stamped ``stamp_s`` (s) is to be processed (it then counts as the last taken)."""
        last = self._last_s
        if (self._rate_hz == 0.0 or last is None or stamp_s < last
                or stamp_s - last >= 1.0 / self._rate_hz - STAMP_TOLERANCE_S):
            self._last_s = stamp_s
            return True
        return False
