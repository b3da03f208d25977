"""The recorder's core without DDS: sequence accounting, status sources, the writer thread and latched topics."""
from __future__ import annotations

import json

from rosbags.highlevel import AnyReader

from us_demonstrations.bag_writer import TYPESTORE, BagWriter
from us_demonstrations.recording import Recording, SequenceTracker, status_source

_T = TYPESTORE.types


def _status(name: str) -> bytes:
    msg = _T["diagnostic_msgs/msg/DiagnosticStatus"](level=0, name=name, message="m", hardware_id="h",
                                                      values=[])
    return bytes(TYPESTORE.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticStatus"))


def _string(text: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(_T["std_msgs/msg/String"](data=text), "std_msgs/msg/String"))


def test_status_source_is_the_diagnostic_name():
    assert status_source(_status("clinician")) == "clinician"
    assert status_source(_status("")) == ""
    assert status_source(b"\x00\x01") == "" and status_source(b"\x07\x07" + bytes(20)) == ""


def test_the_tracker_counts_gaps_per_source_and_restarts():
    t = SequenceTracker()
    for seq in (5, 6, 8, 9):  # 7 lost
        t.add("/a", "", seq)
    for seq in (1, 2):
        t.add("/s", "x", seq)
    for seq in (1, 3):  # another writer on the same topic, 2 lost
        t.add("/s", "y", seq)
    t.add("/a", "", 1)  # the publisher restarted
    t.add("/b", "", None)  # no sequence numbers: counted as published
    assert t.received() == {"/a": 5, "/s": 4, "/b": 1}
    assert t.published() == {"/a": 6, "/s": 5, "/b": 1}
    assert sorted(t.ranges()["/a"]) == [("", 1, 1), ("", 5, 9)]


def test_a_recording_writes_latched_first_then_the_queue_and_counts(tmp_path):
    writer = BagWriter(tmp_path, "demo", topics=["/sim/scenario", "/scan/status"])
    rec = Recording(writer, {"/sim/scenario": _string('{"name": "s1"}'), "/us/mask": b"ignored"}, 1_000).start()
    for seq in (1, 2, 4):
        rec.offer("/scan/status", _status("clinician"), 2_000 + seq, seq, "clinician")
    rec.offer("/not/recorded", b"x", 5_000, 1)
    assert rec.counts() == {"/scan/status": 3, "/sim/scenario": 1}
    summary = rec.close()
    assert rec.written_until_ns == 2_004  # the newest log time written
    assert summary.path == tmp_path / "demo" and summary.errors == ()
    assert summary.recorded == {"/sim/scenario": 1, "/scan/status": 3}
    assert summary.published == {"/sim/scenario": 1, "/scan/status": 4} and summary.lost == {"/scan/status": 1}
    with AnyReader([summary.path]) as reader:
        order = [(c.topic, t) for c, t, _ in reader.messages()]
        custom = reader.readers[0].storage.metadata.custom
    assert order == [("/sim/scenario", 1_000), ("/scan/status", 2_001), ("/scan/status", 2_002),
                     ("/scan/status", 2_004)]
    assert json.loads(custom["recorder.lost"]) == {"/scan/status": 1}


def test_a_bad_message_is_an_error_of_the_summary_not_a_crash(tmp_path):
    rec = Recording(BagWriter(tmp_path, "demo", topics=["/probe/pose"]), {}, 1).start()
    rec.offer("/probe/pose", b"\x00\x01", 10, 1)  # too short for a header stamp
    summary = rec.close()
    assert summary.recorded == {"/probe/pose": 0} and len(summary.errors) == 1 and "/probe/pose" in summary.errors[0]


def test_an_aborted_recording_stays_partial(tmp_path):
    rec = Recording(BagWriter(tmp_path, "demo", topics=["/scan/status"]), {}, 1).start()
    rec.offer("/scan/status", _status("a"), 5, 1)
    summary = rec.abort()
    assert summary.path == tmp_path / "demo.partial" and not (tmp_path / "demo").exists()
