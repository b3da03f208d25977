"""The sim's side of the lockstep (ROS-free): wait, after each output, until its consumers have answered.

With the lockstep on, the sim does not step on before the graph has answered what it published:

- after a state sample, until the controller's command for the *previous* state sample has come
  (the controller, run with ``lockstep: true``, answers every state sample with one command that
  names the sample's stamp); the sim applies it then, so a command acts from one state period
  after the state it was computed from (4 ms at 250 Hz, a fixed delay like a real arm's), and the
  controller computes while the sim steps;
- with ``hand`` on, likewise after a state sample until the hand's wrench for the previous state
  sample has come (the simulated clinician, run with ``lockstep: true``, answers every state sample
  with one /sim/hand_wrench stamped with the sample's stamp, a zero wrench when not guiding); it
  acts from the same instant as the controller's command, so a hand-guided demonstration does not
  depend on the machine's speed either;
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
HAND = "hand"
POLL_S = 0.05  # how often a wait looks at ``stopped``


class Lockstep:
    """Keeps the controller's commands (and the hand's wrenches) by the state stamp they answer and each
    frame consumer's newest done stamp; waits on them.

    Args:
        frame_consumers: the names whose ``/sim/frame_done`` each image waits for.
        timeout_s: wall seconds a participant may take before it is marked absent.
        clock: wall clock (s).
        hand: also wait for the hand's answer to each state sample.
    """

    def __init__(self, frame_consumers: Iterable[str], timeout_s: float,
                 clock: Callable[[], float] = time.monotonic, hand: bool = False) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.frame_consumers = tuple(frame_consumers)
        if len(set(self.frame_consumers)) != len(self.frame_consumers) or not all(self.frame_consumers):
            raise ValueError(f"frame consumers must be distinct, non-empty names, got {list(self.frame_consumers)}")
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self._changed = threading.Condition()
        # per state participant: state stamp (ns) -> its answer (joint velocities; the hand's 6 values)
        self._answers: dict[str, dict[int, tuple[float, ...]]] = {CONTROLLER: {}, **({HAND: {}} if hand else {})}
        self._done_ns = {name: -1 for name in self.frame_consumers}
        self._absent: set[str] = set()

    # ------------------------------------------------------------------ answers (any thread)
    @property
    def hand(self) -> bool:
        """Whether each state sample also waits for the hand's answer."""
        return HAND in self._answers

    def command_received(self, state_ns: int, joint_velocities) -> None:
        """The controller's command for the state sample of ``state_ns`` came (applied by `take_command`)."""
        self._received(CONTROLLER, state_ns, joint_velocities)

    def hand_received(self, state_ns: int, wrench) -> None:
        """The hand's wrench (force N, torque N m, world) for the state sample of ``state_ns`` came
        (applied by `take_hand`); ignored without ``hand``."""
        if self.hand:
            self._received(HAND, state_ns, wrench)

    def _received(self, who: str, state_ns: int, values) -> None:
        with self._changed:
            self._answers[who][int(state_ns)] = tuple(values)
            self._absent.discard(who)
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
    def take_command(self, state_ns: int, stopped: Callable[[], bool]) -> tuple[tuple[float, ...] | None, str | None]:
        """Wait for the command for the state sample of ``state_ns`` and take it (older ones are dropped).

        Returns:
            (the joint velocities, or None when none came: the controller is absent or the sim
            stops), (a line to log when the controller was just marked absent, else None).
        """
        return self._take(CONTROLLER, state_ns, stopped, f"no joint velocity command for the state at {state_ns * 1e-9:.3f} s")

    def take_hand(self, state_ns: int, stopped: Callable[[], bool]) -> tuple[tuple[float, ...] | None, str | None]:
        """Wait for the hand's answer to the state sample of ``state_ns`` (the first answer stamped at or
        after it) and take it (older ones are dropped); (None, None) without ``hand``.

        Returns:
            (the wrench, or None when none came: the hand is absent or the sim stops), (a line to
            log when the hand was just marked absent, else None).
        """
        if not self.hand:
            return None, None
        answers = self._answers[HAND]
        line = self._wait(HAND, lambda: any(k >= state_ns for k in answers), stopped,
                          f"no /sim/hand_wrench for the state at {state_ns * 1e-9:.3f} s")
        with self._changed:
            later = [k for k in answers if k >= state_ns]
            wrench = answers[min(later)] if later else None
            for stamp in [k for k in answers if k <= (min(later) if later else state_ns)]:
                del answers[stamp]
        return wrench, line

    def _take(self, who: str, state_ns: int, stopped: Callable[[], bool],
              what: str) -> tuple[tuple[float, ...] | None, str | None]:
        answers = self._answers[who]
        line = self._wait(who, lambda: state_ns in answers, stopped, what)
        with self._changed:
            answer = answers.get(state_ns)
            for stamp in [k for k in answers if k <= state_ns]:
                del answers[stamp]
        return answer, line

    def wait_answer(self, state_ns: int, stopped: Callable[[], bool]) -> str | None:
        """Wait until every state participant's answer to the state sample of ``state_ns`` is in, leaving
        it for `take_command` / `take_hand`.

        Returns:
            A line to log when a participant was just marked absent, else None.
        """
        lines = [self._wait(who, lambda answers=answers: any(k >= state_ns for k in answers), stopped,
                            f"no answer to the state at {state_ns * 1e-9:.3f} s")
                 for who, answers in self._answers.items()]
        lines = [line for line in lines if line]
        return "; ".join(lines) if lines else None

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
