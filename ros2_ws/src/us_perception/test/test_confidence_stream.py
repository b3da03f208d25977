"""ConfidenceStream without DDS: newest frame wins, arrival order, errors, reconfiguration, close.

Scripted mappers (blocking on events) make every interleaving deterministic; the real mappers
are checked against the exact map at the end.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest

from us_perception import confidence_map
from us_perception.confidence.stream import ConfidenceStream, MapperSettings
from us_perception.synthetic_bmode import StreamSpec, bmode_stream

WAIT_S = 30.0
SETTINGS = MapperSettings(2.0, 90.0, 0.05, "exact", 1)


class GatedMapper:
    """Maps image -> image + 1; a frame whose first pixel is in ``gates`` waits for its event."""

    def __init__(self) -> None:
        self.gates: dict[float, threading.Event] = {}
        self.started: dict[float, threading.Event] = {}
        self.closed = False
        self.calls: list[float] = []

    def gate(self, value: float) -> threading.Event:
        self.gates[value] = threading.Event()
        self.started[value] = threading.Event()
        return self.gates[value]

    def __call__(self, image: np.ndarray) -> np.ndarray:
        value = float(image[0, 0])
        self.calls.append(value)
        if value in self.gates:
            self.started[value].set()
            assert self.gates[value].wait(WAIT_S)
        if value < 0:
            raise ValueError("negative frame")
        return image + 1.0

    def close(self) -> None:
        self.closed = True


class Recorder:
    def __init__(self) -> None:
        self.published: list[tuple[int, str, float]] = []
        self.errors: list[str] = []
        self.event = threading.Condition()

    def publish(self, key, tag, conf) -> None:
        with self.event:
            self.published.append((key, tag, float(conf[0, 0])))
            self.event.notify_all()

    def error(self, message: str) -> None:
        with self.event:
            self.errors.append(message)
            self.event.notify_all()

    def wait(self, condition) -> None:
        with self.event:
            assert self.event.wait_for(condition, WAIT_S)


def frame(value: float) -> np.ndarray:
    return np.full((4, 3), value)


def stream_with(mappers: list[GatedMapper], recorder: Recorder, workers: int = 1) -> ConfidenceStream:
    made = iter(mappers)
    return ConfidenceStream(MapperSettings(2.0, 90.0, 0.05, "fast", 1, workers=workers), recorder.publish,
                            recorder.error, build=lambda settings: next(made))


def test_the_newest_frame_replaces_one_no_worker_has_taken():
    mapper, rec = GatedMapper(), Recorder()
    release = mapper.gate(1.0)
    stream = stream_with([mapper], rec)
    try:
        stream.submit(1, "a", frame(1.0))
        assert mapper.started[1.0].wait(WAIT_S)  # the worker is busy with frame 1
        stream.submit(2, "b", frame(2.0))
        stream.submit(3, "c", frame(3.0))  # replaces frame 2 in the mailbox
        release.set()
        rec.wait(lambda: len(rec.published) == 2)
    finally:
        stream.close()
    assert rec.published == [(1, "a", 2.0), (3, "c", 4.0)] and mapper.calls == [1.0, 3.0]
    assert mapper.closed


def test_when_idle_runs_after_the_maps_in_work_and_at_once_when_none_is():
    """A report about a frame not mapped (the lockstep's done) never overtakes an earlier frame's map."""
    mapper, rec = GatedMapper(), Recorder()
    release, failing = mapper.gate(1.0), mapper.gate(-1.0)
    stream = stream_with([mapper], rec)
    try:
        stream.when_idle(lambda: rec.publish("idle", "now", frame(0.0)))  # nothing in work: on this thread
        assert rec.published == [("idle", "now", 0.0)]
        stream.submit(1, "a", frame(1.0))
        assert mapper.started[1.0].wait(WAIT_S)  # frame 1 on the worker
        stream.when_idle(lambda: rec.publish("idle", "after a", frame(0.0)))
        stream.when_idle(lambda: 1 / 0)  # a failing callback is reported, the next still runs
        stream.when_idle(lambda: rec.publish("idle", "second", frame(0.0)))
        assert len(rec.published) == 1
        release.set()
        rec.wait(lambda: len(rec.published) == 4)
        assert [tag for _, tag, _ in rec.published] == ["now", "a", "after a", "second"]
        assert any("ZeroDivisionError" in e for e in rec.errors)
        stream.submit(2, "bad", frame(-1.0))  # a frame the mapper refuses still ends its work
        assert mapper.started[-1.0].wait(WAIT_S)
        stream.when_idle(lambda: rec.publish("idle", "after bad", frame(0.0)))
        failing.set()
        rec.wait(lambda: len(rec.published) == 5)
        assert rec.published[-1][1] == "after bad" and any("negative frame" in e for e in rec.errors)
    finally:
        release.set()
        failing.set()
        stream.close()


def test_a_map_older_than_one_published_is_dropped():
    mapper, rec = GatedMapper(), Recorder()
    release = mapper.gate(1.0)
    stream = stream_with([mapper], rec, workers=2)
    try:
        stream.submit(1, "old", frame(1.0))
        assert mapper.started[1.0].wait(WAIT_S)
        stream.submit(2, "new", frame(2.0))  # the second worker finishes it first
        rec.wait(lambda: len(rec.published) == 1)
        release.set()
        stream.close()  # waits for the first worker
    finally:
        release.set()
        stream.close()
    assert rec.published == [(2, "new", 3.0)]


def test_a_frame_stamped_in_the_future_does_not_hold_back_the_frames_after_it():
    mapper, rec = GatedMapper(), Recorder()
    stream = stream_with([mapper], rec)
    try:
        stream.submit(2**62, "bad clock", frame(1.0))
        rec.wait(lambda: len(rec.published) == 1)
        stream.submit(5, "good", frame(2.0))  # an earlier stamp, but it came later
        rec.wait(lambda: len(rec.published) == 2)
    finally:
        stream.close()
    assert [tag for _, tag, _ in rec.published] == ["bad clock", "good"]


def test_bad_frames_and_failing_publishes_are_reported_and_the_stream_goes_on():
    mapper, rec = GatedMapper(), Recorder()
    calls = []

    def publish(key, tag, conf):
        calls.append(key)
        if key == 2:
            raise RuntimeError("publisher gone")
        rec.publish(key, tag, conf)

    stream = ConfidenceStream(SETTINGS, publish, rec.error, build=lambda settings: mapper)
    try:
        stream.submit(1, "bad", frame(-1.0))
        rec.wait(lambda: len(rec.errors) == 1)
        stream.submit(2, "unpublishable", frame(2.0))
        rec.wait(lambda: len(rec.errors) == 2)
        stream.submit(3, "good", frame(3.0))
        rec.wait(lambda: len(rec.published) == 1)
    finally:
        stream.close()
    assert "dropped a bad frame" in rec.errors[0] and "negative frame" in rec.errors[0]
    assert "publisher gone" in rec.errors[1]
    assert stream.dropped == 1 and calls == [2, 3] and rec.published == [(3, "good", 4.0)]


def test_reconfigure_closes_the_old_mapper_after_its_frame():
    first, second, rec = GatedMapper(), GatedMapper(), Recorder()
    release = first.gate(1.0)
    stream = stream_with([first, second], rec)
    try:
        stream.submit(1, "a", frame(1.0))
        assert first.started[1.0].wait(WAIT_S)
        stream.reconfigure(SETTINGS)
        assert not first.closed  # its frame is still being mapped
        release.set()
        rec.wait(lambda: len(rec.published) == 1)
        stream.submit(2, "b", frame(2.0))
        rec.wait(lambda: len(rec.published) == 2)
        assert first.closed and second.calls == [2.0] and stream.settings == SETTINGS
    finally:
        stream.close()
    assert second.closed


def test_real_mappers_give_the_exact_map_and_bad_settings_are_refused():
    frames = list(bmode_stream(2, StreamSpec(height=48, width=40, seed=3)))
    rec = Recorder()
    maps = {}

    def publish(key, tag, conf):
        maps[key] = conf
        rec.publish(key, tag, conf)

    stream = ConfidenceStream(MapperSettings(2.0, 90.0, 0.05, "fast", 1), publish, rec.error)
    try:
        stream.submit(1, None, frames[0])
        with pytest.raises(ValueError):
            stream.reconfigure(MapperSettings(2.0, 90.0, 0.05, "fast", 1, threads=3))
        stream.reconfigure(MapperSettings(2.0, 90.0, 0.05, "exact", 1))
        stream.submit(2, None, frames[1])
        rec.wait(lambda: 2 in maps)
    finally:
        stream.close()
    assert np.abs(maps[2] - confidence_map(frames[1])).max() <= 1e-10
    with pytest.raises(ValueError):
        ConfidenceStream(MapperSettings(2.0, 90.0, 0.05, "quick", 1), print, print)
