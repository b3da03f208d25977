"""The QoS profiles of the topic contract (docs/architecture.md), one place for every node and test."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

#: sensor streams (/us/image, /ft/wrench, /us/mask, /us/confidence): best effort, volatile, depth 5
SENSOR = qos_profile_sensor_data
#: a subscriber that only wants the newest sensor sample (no backlog behind a slow callback)
SENSOR_LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                           history=HistoryPolicy.KEEP_LAST)
#: state and results (/joint_states, /probe/pose, /us/features, commands, status): reliable, depth 10
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: latched once-per-change topics (/us/image_info, /sim/scenario): a late subscriber gets the last one
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: /clock: best effort, depth 1 (a late tick is worthless)
CLOCK = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
