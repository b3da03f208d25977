"""Recorded demonstrations (ROS-free): bags in, training arrays and models out.

Modules (docs/demonstrations.md describes the bag format and the training arrays):

- `topics`: the recorded topic contract (name -> type, QoS kind, required for training).
- `bag_writer`: `BagWriter` writes one rosbag2 MCAP bag from serialized CDR (an rclpy raw
  subscription) or rosbags messages, per-topic QoS in the metadata, `BagMetadata` (scenario,
  software version, recorder), completed by a rename of ``<name>.partial``.
- `bag_reader`: `read_bag` / `read_bag_folder` -> `DemonstrationRecord`; unusable bags become
  `SkippedBag(path, reason)`.
- `dataset`: `build_demonstration(record)` -> `Demonstration` (aligned on the image times, cut
  from the first probe motion to centred, (T, D) array `DIM_NAMES`, `OBSERVED_DIMS`, times).
- `training`: `train_from_bags(bags_dir, out_dir)` -> `TrainingResult` (IProMP and
  IntervalIProMP with parameters selected by cross-validation, summary files).
- `synthetic`: `write_synthetic_demonstration` writes a fake scan bag (tests, dry runs).
- `transport`: the Fast DDS profile a recorded graph runs with (shared memory sized so that a
  stalled recorder loses nothing), `with_recording_transport(env)`.

Quick use::

    from us_demonstrations import BagWriter, BagMetadata, train_from_bags

    with BagWriter("bags", "demo_000", metadata=BagMetadata(scenario_name="s0")) as bag:
        bag.write_serialized("/probe/pose", cdr_bytes, receive_time_ns)
    result = train_from_bags("bags", "models")
"""
from .bag_reader import DemonstrationRecord, Series, SkippedBag, StatusSample, find_bags, read_bag, read_bag_folder
from .bag_writer import TYPESTORE, BagMetadata, BagWriter, cdr_header_stamp_ns, software_version
from .dataset import DIM_NAMES, OBSERVED_DIMS, CutRule, Demonstration, build_demonstration, build_demonstrations
from .topics import (CENTRED_KEY, FEATURE_LABELS, IMAGE_INFO_LABELS, MOMENT_LABELS, RECORDED_TOPICS, REQUIRED_TOPICS,
                     QosKind, TopicSpec, bag_qos, recorded_topics, topic_spec)
from .training import MODEL_FILES, TrainingResult, train_from_bags

__all__ = [
    "CENTRED_KEY",
    "DIM_NAMES",
    "FEATURE_LABELS",
    "IMAGE_INFO_LABELS",
    "MODEL_FILES",
    "MOMENT_LABELS",
    "OBSERVED_DIMS",
    "RECORDED_TOPICS",
    "REQUIRED_TOPICS",
    "TYPESTORE",
    "BagMetadata",
    "BagWriter",
    "CutRule",
    "Demonstration",
    "DemonstrationRecord",
    "QosKind",
    "Series",
    "SkippedBag",
    "StatusSample",
    "TopicSpec",
    "TrainingResult",
    "bag_qos",
    "build_demonstration",
    "build_demonstrations",
    "cdr_header_stamp_ns",
    "find_bags",
    "read_bag",
    "read_bag_folder",
    "recorded_topics",
    "software_version",
    "topic_spec",
    "train_from_bags",
]
