"""BagWriter: what AnyReader sees in the bag (topics, types, counts, QoS, metadata, times), completion."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability

from us_demonstrations import TYPESTORE, BagMetadata, BagWriter, cdr_header_stamp_ns, recorded_topics
from us_demonstrations.bag_writer import PARTIAL_SUFFIX

T = TYPESTORE.types


def pose_msg(ns: int, x: float = 0.0):
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                      frame_id="world")
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    return T["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)


def string_msg(text: str):
    return T["std_msgs/msg/String"](data=text)


def test_synthetic_bag_reads_back_with_anyreader(make_bag) -> None:
    path = make_bag("demo_a", images=True, motion_s=2.0, image_rate_hz=20.0, state_rate_hz=50.0, seed=3)
    assert path.name == "demo_a" and (path / "metadata.yaml").is_file() and (path / "demo_a.mcap").is_file()
    assert not (path.parent / ("demo_a" + PARTIAL_SUFFIX)).exists()
    with AnyReader([path]) as reader:
        types = {name: info.msgtype for name, info in reader.topics.items()}
        assert types == {spec.name: spec.msgtype for spec in recorded_topics(images=True)}
        counts = {name: info.msgcount for name, info in reader.topics.items()}
        total = 0.3 + 2.0 + 0.5
        assert counts["/us/features"] == counts["/us/image"] == counts["/us/mask"] == int(total * 20) + 1
        assert counts["/probe/pose"] == counts["/ft/wrench"] == counts["/joint_states"] == int(total * 50) + 1
        assert counts["/sim/scenario"] == counts["/us/image_info"] == 1
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        assert qos["/ft/wrench"][0].reliability is QosReliability.BEST_EFFORT
        assert qos["/us/image"][0].depth == 5
        assert qos["/probe/pose"][0].reliability is QosReliability.RELIABLE and qos["/probe/pose"][0].depth == 10
        assert qos["/sim/scenario"][0].durability is QosDurability.TRANSIENT_LOCAL
        custom = reader.readers[0].storage.metadata.custom
        assert custom["scenario.name"] == "demo_a" and custom["scenario.index"] == "3"
        assert json.loads(custom["scenario.json"])["seed"] == 3
        assert custom["software.version"] and custom["recorded_by"] == "us_demonstrations.synthetic"
        assert custom["stamps.source"] == "header" and json.loads(custom["stamps.clamped"]) == {}
        last: dict[str, int] = {}
        n_read = 0
        for conn, stamp, raw in reader.messages():
            assert stamp >= last.get(conn.topic, 0)
            last[conn.topic] = stamp
            n_read += 1
            if conn.topic == "/probe/pose":
                msg = reader.deserialize(raw, conn.msgtype)
                assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert n_read == sum(counts.values())


def test_serialized_messages_log_at_header_stamp_or_receive_time(tmp_path: Path) -> None:
    with BagWriter(tmp_path, "raw", topics=["/probe/pose", "/sim/scenario"]) as bag:
        data = TYPESTORE.serialize_cdr(pose_msg(7_000_000_123), "geometry_msgs/msg/PoseStamped")
        assert cdr_header_stamp_ns(data) == 7_000_000_123
        assert bag.write_serialized("/probe/pose", data, receive_time_ns=9_000_000_000) == 7_000_000_123
        scenario = TYPESTORE.serialize_cdr(string_msg('{"name": "x"}'), "std_msgs/msg/String")
        assert bag.write_serialized("/sim/scenario", scenario, receive_time_ns=8_000_000_000) == 8_000_000_000
        with pytest.raises(ValueError, match="receive time is needed"):
            bag.write_serialized("/sim/scenario", scenario)
        with pytest.raises(ValueError, match="not a topic of this bag"):
            bag.write_serialized("/us/features", scenario, 1)
    with AnyReader([tmp_path / "raw"]) as reader:
        stamps = {conn.topic: stamp for conn, stamp, _ in reader.messages()}
    assert stamps == {"/probe/pose": 7_000_000_123, "/sim/scenario": 8_000_000_000}


def test_receive_stamp_source_ignores_headers(tmp_path: Path) -> None:
    with BagWriter(tmp_path, "recv", topics=["/probe/pose"], stamp_source="receive") as bag:
        assert bag.write_message("/probe/pose", pose_msg(7_000_000_000), 9_500_000_000) == 9_500_000_000


def test_log_time_never_goes_backwards_within_a_topic(tmp_path: Path) -> None:
    with BagWriter(tmp_path, "back", topics=["/probe/pose", "/sim/scenario"]) as bag:
        assert bag.write_message("/probe/pose", pose_msg(2_000_000_000, 1.0)) == 2_000_000_000
        assert bag.write_message("/probe/pose", pose_msg(1_000_000_000, 2.0)) == 2_000_000_000
        assert bag.write_message("/sim/scenario", string_msg("{}"), 1_500_000_000) == 1_500_000_000
    assert bag.clamped == {"/probe/pose": 1, "/sim/scenario": 0}
    assert bag.counts == {"/probe/pose": 2, "/sim/scenario": 1}
    with AnyReader([bag.path]) as reader:
        assert json.loads(reader.readers[0].storage.metadata.custom["stamps.clamped"]) == {"/probe/pose": 1}
        poses = [(stamp, reader.deserialize(raw, conn.msgtype)) for conn, stamp, raw in reader.messages()
                 if conn.topic == "/probe/pose"]
    assert [s for s, _ in poses] == [2_000_000_000, 2_000_000_000]
    assert [m.pose.position.x for _, m in poses] == [1.0, 2.0]   # kept, in receive order, payload unchanged
    assert poses[1][1].header.stamp.sec == 1


def test_bag_is_partial_until_closed_and_abort_leaves_it_partial(tmp_path: Path) -> None:
    bag = BagWriter(tmp_path, "live", topics=["/probe/pose"]).open()
    bag.write_message("/probe/pose", pose_msg(1_000_000_000))
    assert not (tmp_path / "live").exists() and (tmp_path / ("live" + PARTIAL_SUFFIX)).is_dir()
    bag.abort()
    assert not (tmp_path / "live").exists() and (tmp_path / ("live" + PARTIAL_SUFFIX)).is_dir()
    with BagWriter(tmp_path, "live", topics=["/probe/pose"]) as again:   # a stale .partial is replaced
        again.write_message("/probe/pose", pose_msg(1_000_000_000))
    assert (tmp_path / "live" / "metadata.yaml").is_file()
    assert not (tmp_path / ("live" + PARTIAL_SUFFIX)).exists()
    with pytest.raises(ValueError, match="exists already"):
        BagWriter(tmp_path, "live")


def test_exception_inside_the_context_aborts(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError):
        with BagWriter(tmp_path, "boom", topics=["/probe/pose"]) as bag:
            bag.write_message("/probe/pose", pose_msg(1_000_000_000))
            raise RuntimeError("recorder failed")
    assert not (tmp_path / "boom").exists()


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="plain directory name"):
        BagWriter(tmp_path, "a/b")
    with pytest.raises(ValueError, match="stamp_source"):
        BagWriter(tmp_path, "x", stamp_source="wall")   # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not a recorded topic"):
        BagWriter(tmp_path, "x", topics=["/nope"])
    with pytest.raises(ValueError, match="not JSON"):
        BagMetadata(scenario_json="{oops")
    with pytest.raises(ValueError, match="extra metadata"):
        BagMetadata(extra={"scenario.name": "clash"})
    with BagWriter(tmp_path, "typed", topics=["/probe/pose"]) as bag:
        with pytest.raises(ValueError, match="holds geometry_msgs/msg/PoseStamped"):
            bag.write_message("/probe/pose", string_msg("x"), 1)
    with pytest.raises(ValueError, match="at least 12 bytes"):
        cdr_header_stamp_ns(b"\x00\x01\x00\x00")


def test_metadata_round_trip() -> None:
    meta = BagMetadata(scenario_name="s7", scenario_index=7, scenario_json='{"name": "s7"}', software_version="v1",
                       recorded_by="test", extra={"operator": "A"})
    assert BagMetadata.from_custom_data(meta.to_custom_data()) == meta


def test_rclpy_raw_bytes_are_written_as_they_come(tmp_path: Path) -> None:
    """What an rclpy raw subscription delivers: the CDR of rclpy's own message classes."""
    serialization = pytest.importorskip("rclpy.serialization")
    geometry = pytest.importorskip("geometry_msgs.msg")
    std = pytest.importorskip("std_msgs.msg")
    msg = geometry.PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 3, 250, "world"
    msg.pose.position.x, msg.pose.orientation.w = 0.125, 1.0
    features = std.Float32MultiArray(data=[1.0, 2.0, 3.0, 1.0])
    features.layout.dim = [std.MultiArrayDimension(label="area_m2,centroid_lateral_m,centroid_depth_m,visible",
                                                   size=4, stride=4)]
    with BagWriter(tmp_path, "rclpy", topics=["/probe/pose", "/us/features"]) as bag:
        bag.write_serialized("/probe/pose", serialization.serialize_message(msg), 10**10)
        bag.write_serialized("/us/features", serialization.serialize_message(features), 4 * 10**9)
    with AnyReader([bag.path]) as reader:
        out = {conn.topic: (stamp, reader.deserialize(raw, conn.msgtype)) for conn, stamp, raw in reader.messages()}
    assert out["/probe/pose"][0] == 3_000_000_250
    assert out["/probe/pose"][1].pose.position.x == 0.125 and out["/probe/pose"][1].header.frame_id == "world"
    assert np.array_equal(out["/us/features"][1].data, np.float32([1, 2, 3, 1]))
    assert out["/us/features"][1].layout.dim[0].label.startswith("area_m2")


def _write_poses(bag: BagWriter, seconds: float, period_ns: int = 4_000_000, t0_ns: int = 1_000_000_000) -> int:
    """Poses every ``period_ns`` for ``seconds`` of log time; returns the last stamp (ns)."""
    ns = t0_ns
    for _ in range(round(seconds * 1e9 / period_ns)):
        bag.write_message("/probe/pose", pose_msg(ns))
        ns += period_ns
    return ns - period_ns


def test_a_bag_is_written_in_closed_one_second_segments_and_merged_into_one_file(tmp_path: Path) -> None:
    bag = BagWriter(tmp_path, "seg", topics=["/probe/pose", "/us/features"]).open()
    last = _write_poses(bag, 3.5)
    segments = sorted((tmp_path / ("seg" + PARTIAL_SUFFIX) / "segments").iterdir())
    closed = [s for s in segments if (s / "metadata.yaml").is_file()]
    assert len(segments) == 4 and len(closed) == 3  # the one being written has no footer yet
    with AnyReader(closed) as reader:  # what a kill would leave is readable as it is
        stamps = [s for _, s, _ in reader.messages()]
    assert stamps[0] == 1_000_000_000 and last - stamps[-1] <= 1_000_000_000 and len(stamps) == 750
    path = bag.close()
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "seg.mcap"]
    assert not (tmp_path / ("seg" + PARTIAL_SUFFIX)).exists()
    with AnyReader([path]) as reader:
        counts = {t: info.msgcount for t, info in reader.topics.items()}
        stamps = [s for _, s, _ in reader.messages()]
    assert counts == {"/probe/pose": 875, "/us/features": 0}
    assert stamps == sorted(stamps) and stamps[-1] == last


def test_a_killed_recording_is_recovered_from_its_closed_segments(tmp_path: Path) -> None:
    from us_demonstrations import read_bag
    from us_demonstrations.bag_reader import SkippedBag
    from us_demonstrations.bag_writer import RECOVERED_SUFFIX, recover_partial

    killed = BagWriter(tmp_path, "demo", topics=["/probe/pose"], metadata=BagMetadata(scenario_name="s7")).open()
    last = _write_poses(killed, 2.5)  # then the process dies: nothing is closed
    recovered = recover_partial(tmp_path / ("demo" + PARTIAL_SUFFIX))
    assert recovered == tmp_path / ("demo" + RECOVERED_SUFFIX)
    assert not (tmp_path / ("demo" + PARTIAL_SUFFIX)).exists()
    with AnyReader([recovered]) as reader:
        stamps = [s for _, s, _ in reader.messages()]
    assert stamps[0] == 1_000_000_000 and 0 < last - stamps[-1] <= 1_000_000_000  # at most the last second lost
    with pytest.raises(SkippedBag, match="recovered from a killed recording"):
        read_bag(recovered)  # kept, not trained on
    # a new recording of the same name recovers a stale partial first instead of replacing it
    stale = BagWriter(tmp_path, "demo", topics=["/probe/pose"]).open()
    _write_poses(stale, 1.5)
    with BagWriter(tmp_path, "demo", topics=["/probe/pose"]) as again:
        again.write_message("/probe/pose", pose_msg(5_000_000_000))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo", "demo.recovered", "demo.recovered-2"]
    with pytest.raises(ValueError, match="not a .partial"):
        recover_partial(tmp_path / "demo")
