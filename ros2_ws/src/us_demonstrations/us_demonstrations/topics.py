"""The recorded topic contract: what a demonstration bag holds, with the types and QoS the nodes publish.

One table, `RECORDED_TOPICS`, is the contract shared by the recorder, the bag writer and reader,
replay, and a user who records their own bags on a real robot (docs/demonstrations.md). The
types and QoS are those of the publishers today (us_sim_bridge.sim_node,
us_perception.segmentation_node / confidence_node, us_admittance.admittance_node and the
clinician; us_common.ros.qos holds the same three profiles for rclpy).

QoS kinds:
- ``SENSOR_DATA``: best effort, volatile, keep last 5 (rclpy's ``qos_profile_sensor_data``);
- ``RELIABLE``: reliable, volatile, keep last 10;
- ``LATCHED``: reliable, transient local, keep last 1 (a late subscriber gets the last message).

Float32MultiArray payloads carry one layout dimension whose label names the values, comma
separated (`FEATURE_LABELS`, `MOMENT_LABELS`, `IMAGE_INFO_LABELS`).

The demonstration's centred end: a ``/scan/status`` message (diagnostic_msgs/DiagnosticStatus)
with the key/value ``CENTRED_KEY`` = ``"true"`` (the clinician publishes ``"false"`` while it
works, ``"true"`` once the seroma is centred). A bag without that key uses the feature rule of
`us_demonstrations.dataset`.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

#: /us/features values, in order (us_perception.features.FEATURE_ORDER)
FEATURE_LABELS = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "visible")
#: /us/confidence_moment values, in order (us_perception.confidence_moment.MOMENT_ORDER)
MOMENT_LABELS = ("moment", "moment_normalised", "mean_confidence")
#: /us/image_info values, in order (us_sim_bridge.sim_node.IMAGE_INFO_LABELS)
IMAGE_INFO_LABELS = ("row_spacing_m", "col_spacing_m")
#: the /scan/status key whose value "true" marks the centred end of a demonstration
CENTRED_KEY = "centred"


class QosKind(enum.Enum):
    """The three QoS profiles of the contract.

    ``SENSOR_DATA``: best effort, volatile, keep last 5 (rclpy's ``qos_profile_sensor_data``);
    ``RELIABLE``: reliable, volatile, keep last 10; ``LATCHED``: reliable, transient local, keep last
    1 (a late subscriber gets the last message).
    """

    SENSOR_DATA = "sensor_data"
    RELIABLE = "reliable"
    LATCHED = "latched"


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic.

    Attributes:
        name: the topic name.
        msgtype: the ROS type name, e.g. ``"std_msgs/msg/Float32MultiArray"``.
        qos: the publisher's QoS kind.
        has_header: the type starts with a std_msgs/Header (its stamp is the message time).
        required: training needs it (a bag without it is skipped).
        image: an image stream, left out of a recording made without images.
        description: what it holds (frame, units).
    """

    name: str
    msgtype: str
    qos: QosKind
    has_header: bool
    required: bool
    image: bool
    description: str


RECORDED_TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec("/us/features", "std_msgs/msg/Float32MultiArray", QosKind.RELIABLE, False, True, False,
              "seroma features of each image: " + ", ".join(FEATURE_LABELS) + " (m^2, m, m, 0/1)"),
    TopicSpec("/us/confidence_moment", "std_msgs/msg/Float32MultiArray", QosKind.RELIABLE, False, True, False,
              "confidence moment of each image: " + ", ".join(MOMENT_LABELS)),
    TopicSpec("/probe/pose", "geometry_msgs/msg/PoseStamped", QosKind.RELIABLE, True, True, False,
              "probe face pose in world (m, unit quaternion x y z w)"),
    TopicSpec("/ft/wrench", "geometry_msgs/msg/WrenchStamped", QosKind.SENSOR_DATA, True, False, False,
              "force / torque at the probe, frame probe (N, N m)"),
    TopicSpec("/joint_states", "sensor_msgs/msg/JointState", QosKind.RELIABLE, True, False, False,
              "Panda joint positions (rad), velocities (rad/s), efforts"),
    TopicSpec("/scan/status", "diagnostic_msgs/msg/DiagnosticStatus", QosKind.RELIABLE, False, False, False,
              f"controller and clinician status; key '{CENTRED_KEY}' = 'true' marks the centred end"),
    TopicSpec("/sim/scenario", "std_msgs/msg/String", QosKind.LATCHED, False, False, False,
              "the scenario's JSON object (sim only)"),
    TopicSpec("/us/image_info", "std_msgs/msg/Float32MultiArray", QosKind.LATCHED, False, False, False,
              "image pixel spacing: " + ", ".join(IMAGE_INFO_LABELS) + " (m)"),
    TopicSpec("/us/image", "sensor_msgs/msg/Image", QosKind.SENSOR_DATA, True, False, True,
              "B-mode image, mono8, frame probe, rows = depth"),
    TopicSpec("/us/mask", "sensor_msgs/msg/Image", QosKind.SENSOR_DATA, True, False, True,
              "segmentation mask, mono8 0 / 255, the image's header"),
)

TOPICS_BY_NAME: dict[str, TopicSpec] = {spec.name: spec for spec in RECORDED_TOPICS}
REQUIRED_TOPICS: tuple[str, ...] = tuple(spec.name for spec in RECORDED_TOPICS if spec.required)


def recorded_topics(images: bool = True) -> tuple[TopicSpec, ...]:
    """The topics a recording holds.

    Args:
        images: include the image streams (``/us/image``, ``/us/mask``).

    Returns:
        The specs, in the order of `RECORDED_TOPICS`.
    """
    return tuple(spec for spec in RECORDED_TOPICS if images or not spec.image)


def topic_spec(name: str) -> TopicSpec:
    """The spec of a recorded topic (ValueError naming the known topics for any other name)."""
    try:
        return TOPICS_BY_NAME[name]
    except KeyError:
        raise ValueError(f"'{name}' is not a recorded topic (known: {', '.join(TOPICS_BY_NAME)})") from None


_ZERO = QosTime(0, 0)
_DEPTH = {QosKind.SENSOR_DATA: 5, QosKind.RELIABLE: 10, QosKind.LATCHED: 1}
_RELIABILITY = {QosKind.SENSOR_DATA: QosReliability.BEST_EFFORT, QosKind.RELIABLE: QosReliability.RELIABLE,
                QosKind.LATCHED: QosReliability.RELIABLE}
_DURABILITY = {QosKind.SENSOR_DATA: QosDurability.VOLATILE, QosKind.RELIABLE: QosDurability.VOLATILE,
               QosKind.LATCHED: QosDurability.TRANSIENT_LOCAL}


def bag_qos(kind: QosKind) -> Qos:
    """The rosbags `Qos` of a kind, as stored in a bag's ``offered_qos_profiles`` (what ``ros2 bag
    play`` offers on replay)."""
    return Qos(history=QosHistory.KEEP_LAST, depth=_DEPTH[kind], reliability=_RELIABILITY[kind],
               durability=_DURABILITY[kind], deadline=_ZERO, lifespan=_ZERO, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=_ZERO, avoid_ros_namespace_conventions=False)


def qos_kind_of(profile: Qos) -> QosKind:
    """The contract kind a stored QoS profile matches by reliability and durability (ValueError if none)."""
    for kind in QosKind:
        if (profile.reliability, profile.durability) == (_RELIABILITY[kind], _DURABILITY[kind]):
            return kind
    raise ValueError(f"QoS {profile.reliability.name} / {profile.durability.name} is none of the contract's kinds")
