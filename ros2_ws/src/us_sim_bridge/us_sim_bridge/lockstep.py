"""The sim's side of the lockstep (ROS-free): wait, after each output, until its consumers have answered.

With the lockstep on, the sim does not step on before the graph has answered what it published:

- after a state sample, until the controller's next joint velocity command has come (the
  controller, run with ``lockstep: true``, answers every state sample with one command);
- before the next image, until every *frame consumer* (by name) has reported that it is done with
  the previous one (``/sim/frame_done``: the image's stamp, ``frame_id`` = the consumer's name).
  The sim steps on meanwhile (the image pipeline works while the control loop runs); a consumer's
  answer to an image takes effect one image period after it (the navigator stamps its target so,
  the controller applies a target at its stamp), a fixed latency like a real system's.

So each answer takes effect at the same instant of sim time however slow the machine is, and the
sim runs as fast as the slowest answer allows. A participant that does not answer within
``timeout_s`` of wall time is marked absent (a dead or stopped node must not freeze the sim): the
sim stops waiting for it, paced by its real-time factor, until it answers again. `wait_command`
and `wait_frame` then return a line saying so, for the node to log.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable

CONTROLLER = "controller"
POLL_S = 0.05  # how often a wait looks at ``stopped``


class Lockstep:
    """Counts the controller's commands and each frame consumer's newest done stamp; waits on them.

    Args:
        frame_consumers: the names whose ``/sim/frame_done`` each image waits for.
        timeout_s: wall seconds a participant may take before it is marked absent.
        clock: wall clock (s).
    """

    def __init__(self, frame_consumers: Iterable[str], timeout_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.frame_consumers = tuple(frame_consumers)
        if len(set(self.frame_consumers)) != len(self.frame_consumers) or not all(self.frame_consumers):
            raise ValueError(f"frame consumers must be distinct, non-empty names, got {list(self.frame_consumers)}")
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self._changed = threading.Condition()
        self._commands = 0
        self._done_ns = {name: -1 for name in self.frame_consumers}
        self._absent: set[str] = set()

    # ------------------------------------------------------------------ answers (any thread)
    @property
    def commands(self) -> int:
        """How many commands have come so far (take it before publishing a state sample)."""
        with self._changed:
            return self._commands

    def command_received(self) -> None:
        """A joint velocity command came (refused ones count: the controller did answer)."""
        with self._changed:
            self._commands += 1
            self._absent.discard(CONTROLLER)
            self._changed.notify_all()

    def frame_done(self, consumer: str, stamp_ns: int) -> bool:
        """``consumer`` is done with the image of ``stamp_ns``; False for a name not waited for."""
        with self._changed:
            if consumer not in self._done_ns:
                return False
            self._done_ns[consumer] = max(self._done_ns[consumer], int(stamp_ns))
            self._absent.discard(consumer)
            self._changed.notify_all()
            return True

    def absent(self) -> tuple[str, ...]:
        """The participants not waited for now (they timed out and have not answered since)."""
        with self._changed:
            return tuple(sorted(self._absent))

    # ------------------------------------------------------------------ waits (the sim's thread)
    def wait_command(self, commands_before: int, stopped: Callable[[], bool]) -> str | None:
        """Wait until a command has come after ``commands_before`` (the `commands` count taken before
        the state sample was published).

        Returns:
            A line to log when the controller was just marked absent, else None.
        """
        return self._wait(CONTROLLER, lambda: self._commands > commands_before, stopped,
                          "no joint velocity command")

    def wait_frame(self, stamp_ns: int, stopped: Callable[[], bool]) -> str | None:
        """Wait until every present frame consumer is done with the image of ``stamp_ns``.

        Returns:
            A line to log when a consumer was just marked absent, else None.
        """
        lines = [self._wait(name, lambda name=name: self._done_ns[name] >= stamp_ns, stopped,
                            f"no /sim/frame_done for the image at {stamp_ns * 1e-9:.3f} s")
                 for name in self.frame_consumers]
        lines = [line for line in lines if line]
        return "; ".join(lines) if lines else None

    def _wait(self, who: str, answered: Callable[[], bool], stopped: Callable[[], bool], what: str) -> str | None:
        deadline = self._clock() + self.timeout_s
        with self._changed:
            while not answered():
                if who in self._absent or stopped():
                    return None
                left = deadline - self._clock()
                if left <= 0:
                    self._absent.add(who)
                    return (f"lockstep: {what} from {who} within {self.timeout_s:g} s; not waiting for it until it "
                            f"answers again")
                self._changed.wait(min(left, POLL_S))
        return None
