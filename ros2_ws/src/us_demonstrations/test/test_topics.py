"""The recorded topic contract against the publishers' own constants and QoS profiles."""
from __future__ import annotations

import pytest

from us_demonstrations import topics
from us_demonstrations.topics import QosKind, bag_qos, qos_kind_of, recorded_topics, topic_spec


def test_every_topic_of_the_issue_is_in_the_contract_once() -> None:
    names = [spec.name for spec in topics.RECORDED_TOPICS]
    assert names == ["/us/features", "/us/confidence_moment", "/probe/pose", "/ft/wrench", "/joint_states",
                     "/scan/status", "/sim/scenario", "/us/image_info", "/us/image", "/us/mask"]
    assert topics.REQUIRED_TOPICS == ("/us/features", "/us/confidence_moment", "/probe/pose")
    assert [s.name for s in recorded_topics(images=False)] == names[:-2]


def test_types_and_headers() -> None:
    assert topic_spec("/sim/scenario").msgtype == "std_msgs/msg/String"
    assert topic_spec("/us/image_info").msgtype == "std_msgs/msg/Float32MultiArray"
    assert topic_spec("/scan/status").msgtype == "diagnostic_msgs/msg/DiagnosticStatus"
    stamped = {s.name for s in topics.RECORDED_TOPICS if s.has_header}
    assert stamped == {"/probe/pose", "/ft/wrench", "/joint_states", "/us/image", "/us/mask"}
    with pytest.raises(ValueError, match="not a recorded topic"):
        topic_spec("/sim/ground_truth/mask")


def test_labels_match_the_publishing_packages() -> None:
    features = pytest.importorskip("us_perception.features")
    moment = pytest.importorskip("us_perception.confidence_moment")
    assert topics.FEATURE_LABELS == features.FEATURE_ORDER
    assert topics.MOMENT_LABELS == moment.MOMENT_ORDER


def test_qos_matches_the_node_toolkit_profiles() -> None:
    qos = pytest.importorskip("us_common.ros.qos")
    profiles = {QosKind.SENSOR_DATA: qos.SENSOR, QosKind.RELIABLE: qos.RELIABLE, QosKind.LATCHED: qos.LATCHED}
    for kind, profile in profiles.items():
        stored = bag_qos(kind)
        assert stored.depth == profile.depth
        assert stored.reliability.name == profile.reliability.name
        assert stored.durability.name == profile.durability.name
        assert qos_kind_of(stored) is kind
    assert topic_spec("/ft/wrench").qos is QosKind.SENSOR_DATA
    assert topic_spec("/us/image").qos is QosKind.SENSOR_DATA
    assert topic_spec("/probe/pose").qos is QosKind.RELIABLE
    assert topic_spec("/sim/scenario").qos is QosKind.LATCHED
