"""The sim's lockstep without DDS: waits end on the answers, an absent participant stops being waited for."""
from __future__ import annotations

import threading

import pytest

from us_sim_bridge.lockstep import Lockstep


class FakeClock:
    """Wall time that moves only when a wait times out (the Condition's real timeout is bounded by POLL_S)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 0.3  # every look at the clock takes 0.3 s: a 1 s timeout passes after a few polls
        return self.now


def test_the_command_for_a_state_ends_the_wait_and_is_taken_once():
    lockstep = Lockstep((), timeout_s=5.0)
    threading.Timer(0.05, lockstep.command_received, (4_000_000, [0.1] * 7)).start()
    command, line = lockstep.take_command(4_000_000, lambda: False)
    assert command == (0.1,) * 7 and line is None and lockstep.absent() == ()
    # commands for later states are kept for their turn, older ones dropped when a newer one is taken
    lockstep.command_received(8_000_000, [0.2] * 7)
    lockstep.command_received(12_000_000, [0.3] * 7)
    assert lockstep.take_command(12_000_000, lambda: False)[0] == (0.3,) * 7
    lockstep.command_received(16_000_000, [0.4] * 7)
    assert lockstep.take_command(16_000_000, lambda: False)[0] == (0.4,) * 7


def test_waiting_for_an_answer_leaves_the_command_for_its_turn():
    lockstep = Lockstep((), timeout_s=5.0)
    lockstep.command_received(4_000_000, [0.1] * 7)
    threading.Timer(0.05, lockstep.command_received, (8_000_000, [0.2] * 7)).start()
    assert lockstep.wait_answer(8_000_000, lambda: False) is None  # ends once the answer to 8 ms is in
    assert lockstep.take_command(8_000_000, lambda: False)[0] == (0.2,) * 7  # still there to take
    silent = Lockstep((), timeout_s=1.0, clock=FakeClock())
    line = silent.wait_answer(4_000_000, lambda: False)
    assert line and "controller" in line and silent.absent() == ("controller",)


def test_with_the_hand_each_state_also_waits_for_its_wrench():
    lockstep = Lockstep((), timeout_s=5.0, hand=True)
    assert lockstep.hand
    threading.Timer(0.05, lockstep.hand_received, (4_000_000, [1.0, 0, 0, 0, 0, 0])).start()
    wrench, line = lockstep.take_hand(4_000_000, lambda: False)
    assert wrench == (1.0, 0, 0, 0, 0, 0) and line is None
    # a skipped sample: the first answer after it stands in (and the ones before it are dropped)
    lockstep.hand_received(12_000_000, [2.0] * 6)
    lockstep.hand_received(16_000_000, [3.0] * 6)
    assert lockstep.take_hand(8_000_000, lambda: False)[0] == (2.0,) * 6
    assert lockstep.take_hand(16_000_000, lambda: False)[0] == (3.0,) * 6
    # a pause waits for both participants
    lockstep.command_received(20_000_000, [0.0] * 7)
    threading.Timer(0.05, lockstep.hand_received, (20_000_000, [0.0] * 6)).start()
    assert lockstep.wait_answer(20_000_000, lambda: False) is None
    silent = Lockstep((), timeout_s=1.0, clock=FakeClock(), hand=True)
    silent.command_received(4_000_000, [0.0] * 7)
    wrench, line = silent.take_hand(4_000_000, lambda: False)
    assert wrench is None and "hand" in line and silent.absent() == ("hand",)
    assert silent.take_command(4_000_000, lambda: False) == ((0.0,) * 7, None)


def test_without_the_hand_its_wrenches_are_not_waited_for():
    lockstep = Lockstep((), timeout_s=5.0)
    lockstep.hand_received(4_000_000, [1.0] * 6)
    assert not lockstep.hand and lockstep.take_hand(4_000_000, lambda: False) == (None, None)
    lockstep.command_received(4_000_000, [0.0] * 7)
    assert lockstep.wait_answer(4_000_000, lambda: False) is None


def test_each_frame_consumer_must_be_done_with_the_image():
    lockstep = Lockstep(("navigator", "recorder"), timeout_s=5.0)
    lockstep.frame_done("navigator", 100)
    assert not lockstep.frame_done("someone_else", 100)  # not waited for
    threading.Timer(0.05, lockstep.frame_done, ("recorder", 100)).start()
    assert lockstep.wait_frame(100, lambda: False) is None
    assert lockstep.wait_frame(50, lambda: False) is None  # an older image: already done


def test_a_silent_participant_is_marked_absent_until_it_answers():
    lockstep = Lockstep(("navigator",), timeout_s=1.0, clock=FakeClock())
    line = lockstep.wait_frame(100, lambda: False)
    assert line and "navigator" in line and "1 s" in line
    assert lockstep.absent() == ("navigator",)
    assert lockstep.wait_frame(200, lambda: False) is None  # absent: not waited for, nothing more logged
    lockstep.frame_done("navigator", 200)
    assert lockstep.absent() == ()
    command, line = lockstep.take_command(4_000_000, lambda: False)
    assert command is None and line and "controller" in line and lockstep.absent() == ("controller",)
    assert lockstep.take_command(8_000_000, lambda: False) == (None, None)  # absent: not waited for
    lockstep.command_received(12_000_000, [0.0] * 7)
    assert lockstep.absent() == ()


def test_a_stop_ends_a_wait():
    lockstep = Lockstep(("navigator",), timeout_s=60.0)
    stop = threading.Event()
    threading.Timer(0.05, stop.set).start()
    assert lockstep.wait_frame(100, stop.is_set) is None
    assert lockstep.absent() == ()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="timeout_s"):
        Lockstep((), timeout_s=0.0)
    with pytest.raises(ValueError, match="distinct"):
        Lockstep(("navigator", "navigator"), timeout_s=1.0)
