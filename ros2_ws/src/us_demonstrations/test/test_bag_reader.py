"""read_bag / read_bag_folder: decoded records, and every unusable bag skipped with its reason."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from us_demonstrations import (FEATURE_LABELS, MOMENT_LABELS, TYPESTORE, BagWriter, SkippedBag, find_bags, read_bag,
                               read_bag_folder)
from us_demonstrations.bag_writer import PARTIAL_SUFFIX
from us_demonstrations.topics import QosKind, TopicSpec


def test_record_holds_every_stream(make_bag) -> None:
    path = make_bag("demo", seed=2, image_rate_hz=25.0, state_rate_hz=80.0, images=True)
    record = read_bag(path)
    assert record.name == "demo" and record.path == path
    assert record.features.labels == FEATURE_LABELS and record.confidence.labels == MOMENT_LABELS
    n_images = int(3.8 * 25) + 1
    assert record.features.values.shape == (n_images, 4) and record.confidence.values.shape == (n_images, 3)
    assert record.poses.values.shape == (int(3.8 * 80) + 1, 7) and record.pose_frame == "world"
    assert np.allclose(np.linalg.norm(record.poses.values[:, 3:], axis=1), 1.0)
    assert record.wrenches is not None and record.wrenches.values.shape == (len(record.poses), 6)
    assert record.wrench_frame == "probe"
    assert record.joint_positions is not None and record.joint_positions.labels[0] == "panda_joint1"
    assert record.message_counts["/us/image"] == n_images
    # stamps: s since the first message; features are logged 2 ms after their image
    assert record.features.stamps[0] == pytest.approx(0.002, abs=1e-9)
    assert np.allclose(np.diff(record.features.stamps), 1 / 25)
    assert np.all(np.diff(record.poses.stamps) > 0)
    assert record.statuses[0].name == "clinician" and record.statuses[0].values == {"centred": "false"}
    assert record.statuses[-1].values == {"centred": "true"} and record.statuses[0].level == 0
    assert record.scenario == {"name": "demo", "synthetic": True, "seed": 2}
    assert record.image_info == pytest.approx({"row_spacing_m": 2e-4, "col_spacing_m": 2e-4})
    assert record.metadata.scenario_name == "demo" and record.metadata.scenario_index == 2
    assert record.features.column("visible").min() == 1.0
    with pytest.raises(KeyError, match="no column"):
        record.features.column("nope")


def test_bare_mcap_file_is_a_bag(make_bag, tmp_path: Path) -> None:
    path = make_bag("bare")
    bare = tmp_path / "loose" / "bare.mcap"
    bare.parent.mkdir()
    shutil.copy(path / "bare.mcap", bare)
    record = read_bag(bare)
    assert record.name == "bare" and len(record.features) == len(read_bag(path).features)
    assert record.metadata.scenario_name == ""           # custom data lives in metadata.yaml only
    assert record.scenario == {"name": "bare", "synthetic": True, "seed": 0}   # from /sim/scenario


def _reason(path: Path) -> str:
    with pytest.raises(SkippedBag) as info:
        read_bag(path)
    assert info.value.path == path and "\n" not in info.value.reason
    return info.value.reason


def test_corrupted_truncated_empty_missing_and_partial_bags_are_skipped(make_bag, tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    good = make_bag("good_0"), make_bag("good_1", seed=1)
    corrupted = make_bag("corrupted")
    (corrupted / "corrupted.mcap").write_bytes(np.random.default_rng(0).bytes(4096))
    truncated = make_bag("truncated")
    data = (truncated / "truncated.mcap").read_bytes()
    (truncated / "truncated.mcap").write_bytes(data[: len(data) // 2])
    with BagWriter(bags, "empty"):
        pass
    no_features = make_bag("no_features", omit_topics=["/us/features"])
    partial = BagWriter(bags, "killed", topics=["/probe/pose"]).open()   # a recorder killed mid-way
    partial.write_serialized("/probe/pose", TYPESTORE.serialize_cdr(
        TYPESTORE.types["geometry_msgs/msg/PoseStamped"](
            header=TYPESTORE.types["std_msgs/msg/Header"](
                stamp=TYPESTORE.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="world"),
            pose=TYPESTORE.types["geometry_msgs/msg/Pose"](
                position=TYPESTORE.types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=TYPESTORE.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))),
        "geometry_msgs/msg/PoseStamped"))
    (bags / "junk.mcap").write_bytes(os.urandom(100))

    assert _reason(corrupted).startswith("corrupted bag (not an MCAP file)")
    assert _reason(truncated).startswith("truncated bag")
    assert _reason(bags / "empty") == "empty bag (no messages)"
    assert _reason(no_features) == "missing required topic(s) /us/features"
    assert _reason(bags / ("killed" + PARTIAL_SUFFIX)).startswith("incomplete recording")

    records, skipped = read_bag_folder(bags)
    assert [r.path for r in records] == list(good)
    reasons = {s.path.name: s.reason for s in skipped}
    assert set(reasons) == {"corrupted", "truncated", "empty", "no_features", "killed.partial", "junk.mcap"}
    assert all(r for r in reasons.values())


def test_too_few_messages_and_wrong_types(make_bag, tmp_path: Path) -> None:
    short = make_bag("short", rest_s=0.0, motion_s=0.1, end_rest_s=0.0, image_rate_hz=30.0)
    assert _reason(short) == "too few messages: /us/features has 4, /us/confidence_moment has 4 (at least 10 needed)"
    assert len(read_bag(short, min_messages=4).features) == 4
    wrong = TopicSpec("/us/features", "std_msgs/msg/String", QosKind.RELIABLE, False, True, False, "wrong")
    with BagWriter(tmp_path, "wrong", topics=[wrong, "/probe/pose", "/us/confidence_moment"]) as bag:
        bag.write_message("/us/features", TYPESTORE.types["std_msgs/msg/String"](data="x"), 1)
    assert _reason(tmp_path / "wrong") == ("/us/features has type std_msgs/msg/String, "
                                           "expected std_msgs/msg/Float32MultiArray")


def test_malformed_features_message_skips_the_bag(tmp_path: Path) -> None:
    T = TYPESTORE.types
    with BagWriter(tmp_path, "bad", topics=["/us/features", "/us/confidence_moment", "/probe/pose"]) as bag:
        for i in range(12):
            dim = T["std_msgs/msg/MultiArrayDimension"](label="area_m2,centroid_lateral_m", size=2, stride=2)
            values = np.float32([1.0, np.nan if i == 5 else 0.0])
            layout = T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0)
            msg = T["std_msgs/msg/Float32MultiArray"](layout=layout, data=values)
            bag.write_message("/us/features", msg, 10**9 + i)
            bag.write_message("/us/confidence_moment", msg, 10**9 + i)
            bag.write_message("/probe/pose", T["geometry_msgs/msg/PoseStamped"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=i),
                                                frame_id="world"),
                pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                                 orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                              w=1.0))))
    assert _reason(tmp_path / "bad") == "/us/features message 5 has non-finite values [1.0, nan]"


def test_find_bags_does_not_descend_into_bags_and_reports_missing_folders(make_bag, tmp_path: Path) -> None:
    nested = make_bag("inner", folder=tmp_path / "bags" / "day1")
    top = make_bag("top")
    assert find_bags(tmp_path / "bags") == [nested, top]
    assert find_bags(top) == [top]
    with pytest.raises(FileNotFoundError, match="no such folder"):
        find_bags(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert read_bag_folder(empty) == ([], [])


def test_bag_listing_more_messages_than_it_holds_is_truncated(make_bag) -> None:
    path = make_bag("listed")
    meta = path / "metadata.yaml"
    n = read_bag(path).message_counts["/us/features"]
    text = meta.read_text()
    block = text.index("name: /us/features")
    start = text.rindex(f"message_count: {n}", 0, block)
    meta.write_text(text[:start] + f"message_count: {n + 5}" + text[start + len(f"message_count: {n}"):])
    assert _reason(path) == f"truncated: read fewer messages than the bag lists (/us/features: {n} of {n + 5})"
