"""One recording session of the recorder node (ROS-free): a writer thread, counts, lost messages.

`Recording` sits between the recorder node's raw subscriptions and a `BagWriter`: a callback
only hands the serialized bytes to `Recording.offer` (a queue put, so the executor keeps up with
the image rate), and a thread of its own writes them to the bag in arrival order. The latched
topics' last messages (published before the recording started, e.g. ``/sim/scenario`` and
``/us/image_info``) are written first, at the start time, so every bag holds them.

Published versus recorded: every DDS sample carries its publisher's publication sequence number
(rclpy's message info). `SequenceTracker` follows them per topic and per source (the publisher;
on ``/scan/status``, which several nodes publish, the DiagnosticStatus name) and counts, for each
run of consecutive numbers, how many the publisher sent between the first and the last one this
recording received. ``published - recorded`` are messages lost on the way (0 when the QoS and
the queues are right). A publisher that restarts (numbers start again) opens a new run. rclpy
does not say which writer sent a sample, so a topic is taken to have one publisher, except
/scan/status, where each writer is taken to publish under one DiagnosticStatus name.
"""
from __future__ import annotations

import json
import queue
import struct
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from .bag_writer import BagWriter

_STOP = object()


def status_source(data: bytes | memoryview) -> str:
    """The ``name`` of a serialized diagnostic_msgs/DiagnosticStatus (its publisher), '' if unreadable.

    CDR layout: 4-byte encapsulation, uint8 level, padding to 4, uint32 length (with the NUL), the name.
    """
    raw = bytes(data[:4096])
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        return ""
    (length,) = struct.unpack("<I" if raw[1] == 1 else ">I", raw[8:12])
    if length < 1 or 12 + length > len(raw):
        return ""
    return raw[12:12 + length - 1].decode("utf-8", errors="replace")


@dataclass
class _Run:
    first: int
    last: int
    received: int = 1


class SequenceTracker:
    """Publication sequence numbers per (topic, source): how many were published, how many arrived."""

    def __init__(self) -> None:
        self._runs: dict[tuple[str, str], list[_Run]] = {}
        self._unnumbered: dict[str, int] = {}

    def add(self, topic: str, source: str, sequence: int | None) -> None:
        """Count one received message.

        Args:
            topic: the topic.
            source: the publisher (sequence numbers are per topic and source).
            sequence: its publication sequence number; None or <= 0 (the middleware gives none) counts
                it as published.
        """
        if sequence is None or sequence <= 0:
            self._unnumbered[topic] = self._unnumbered.get(topic, 0) + 1
            return
        runs = self._runs.setdefault((topic, source), [])
        if runs and sequence > runs[-1].last:
            runs[-1].last = sequence
            runs[-1].received += 1
        elif runs and runs[-1].first <= sequence <= runs[-1].last:  # late (reordered) arrival
            runs[-1].received += 1
        else:  # the first one, or the publisher started again
            runs.append(_Run(sequence, sequence))

    def published(self) -> dict[str, int]:
        """Topic -> messages its publishers sent from the first to the last one received."""
        out = dict(self._unnumbered)
        for (topic, _), runs in self._runs.items():
            out[topic] = out.get(topic, 0) + sum(r.last - r.first + 1 for r in runs)
        return out

    def received(self) -> dict[str, int]:
        """Topic -> messages received."""
        out = dict(self._unnumbered)
        for (topic, _), runs in self._runs.items():
            out[topic] = out.get(topic, 0) + sum(r.received for r in runs)
        return out

    def ranges(self) -> dict[str, list[tuple[str, int, int]]]:
        """Topic -> (source, first, last) sequence numbers of each run (for checks from outside)."""
        out: dict[str, list[tuple[str, int, int]]] = {}
        for (topic, source), runs in self._runs.items():
            out.setdefault(topic, []).extend((source, r.first, r.last) for r in runs)
        return out


@dataclass(frozen=True)
class RecordingSummary:
    """What a finished recording holds.

    Attributes:
        path: the complete bag (or the ``.partial`` directory of an aborted one).
        recorded: topic -> messages written to the bag (latched ones included).
        published: topic -> messages published during the recording (`SequenceTracker`).
        lost: topic -> published - received, topics with losses only.
        clamped: topic -> messages logged at their topic's previous time (`BagWriter.clamped`).
        errors: messages that could not be written, with the reason (empty normally).
        sequence_ranges: `SequenceTracker.ranges`.
    """

    path: Path
    recorded: dict[str, int]
    published: dict[str, int]
    lost: dict[str, int]
    clamped: dict[str, int]
    errors: tuple[str, ...] = ()
    sequence_ranges: dict[str, list[tuple[str, int, int]]] = field(default_factory=dict)

    def to_json(self) -> dict:
        """A JSON-able dict (the recorder's ``~/stop`` answer)."""
        return {"bag": str(self.path), "recorded": self.recorded, "published": self.published, "lost": self.lost,
                "clamped": self.clamped, "errors": list(self.errors),
                "sequence_ranges": {t: [list(r) for r in rs] for t, rs in self.sequence_ranges.items()}}


class Recording:
    """One bag being written by a thread of its own (module docstring).

    Args:
        writer: a `BagWriter` not opened yet; `start` opens it.
        latched: topic -> serialized last message of each latched topic to write first.
        start_ns: the recording's start time on the recorder's clock (ns): the log time of the
            latched messages.
    """

    def __init__(self, writer: BagWriter, latched: Mapping[str, bytes], start_ns: int) -> None:
        self.writer = writer
        self._latched = dict(latched)
        self._start_ns = int(start_ns)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._tracker = SequenceTracker()
        self._errors: list[str] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._topics = set(writer.counts)
        self._newest_ns = 0

    @property
    def topics(self) -> set[str]:
        """The topics this bag holds."""
        return set(self._topics)

    def start(self) -> Recording:
        """Open the bag, write the latched messages, start the writer thread; returns self."""
        self.writer.open()
        for topic, data in self._latched.items():
            if topic in self._topics:
                self._write(topic, data, self._start_ns)
        self._thread = threading.Thread(target=self._drain, name="bag_writer", daemon=True)
        self._thread.start()
        return self

    def offer(self, topic: str, data: bytes, receive_ns: int, sequence: int | None = None, source: str = "") -> None:
        """Queue one received message (cheap: called from the subscription callback).

        Messages of topics not recorded are ignored.

        Args:
            topic: the topic.
            data: the serialized CDR bytes.
            receive_ns: the receive time (ns).
            sequence: its publication sequence number, if the middleware gives one.
            source: the publisher (for the sequence count).
        """
        if topic not in self._topics:
            return
        with self._lock:
            self._tracker.add(topic, source, sequence)
        self._queue.put((topic, data, receive_ns))

    def counts(self) -> dict[str, int]:
        """Topic -> messages received so far (latched ones included)."""
        with self._lock:
            received = self._tracker.received()
        return {t: received.get(t, 0) + (t in self._latched) for t in sorted(self._topics)}

    @property
    def written_until_ns(self) -> int:
        """The newest log time written so far (ns; 0 before the first message)."""
        return self._newest_ns

    def _write(self, topic: str, data: bytes, receive_ns: int) -> None:
        try:
            self._newest_ns = max(self._newest_ns, self.writer.write_serialized(topic, data, receive_ns))
        except ValueError as exc:
            self._errors.append(f"{topic}: {exc}")

    def _drain(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            self._write(*item)

    def _finish(self) -> None:
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
            self._thread = None

    def close(self) -> RecordingSummary:
        """Write what is queued, complete the bag (rename from ``.partial``) and summarise it.

        The counts also go into the bag's metadata: ``recorder.recorded``, ``recorder.published``
        and ``recorder.lost`` (JSON objects topic -> messages).
        """
        self._finish()
        counts = self._summary(self.writer.path)
        meta = self.writer.metadata
        extra = {**meta.extra, "recorder.recorded": json.dumps(counts.recorded),
                 "recorder.published": json.dumps(counts.published), "recorder.lost": json.dumps(counts.lost)}
        self.writer.set_metadata(replace(meta, extra=extra))
        path = self.writer.close()
        return replace(counts, path=path)

    def abort(self) -> RecordingSummary:
        """Stop without completing the bag (it stays ``.partial``)."""
        self._finish()
        self.writer.abort()
        return self._summary(self.writer.partial_path)

    def _summary(self, path: Path) -> RecordingSummary:
        with self._lock:
            published = self._tracker.published()
            received = self._tracker.received()
            ranges = self._tracker.ranges()
        for topic in self._latched:
            if topic in self._topics:  # written from the cache: published before, kept once
                published[topic] = published.get(topic, 0) + 1
                received[topic] = received.get(topic, 0) + 1
        recorded = dict(self.writer.counts)
        published = {t: published.get(t, 0) for t in recorded}
        lost = {t: published[t] - received.get(t, 0) for t in recorded if published[t] > received.get(t, 0)}
        return RecordingSummary(path=path, recorded=recorded, published=published, lost=lost,
                                clamped={t: n for t, n in self.writer.clamped.items() if n},
                                errors=tuple(self._errors), sequence_ranges=ranges)

