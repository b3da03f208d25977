"""Read demonstration bags (rosbag2 directories or bare .mcap files) into typed records.

`read_bag` decodes one bag with ``rosbags.highlevel.AnyReader`` into a `DemonstrationRecord`;
`read_bag_folder` reads every bag under a folder. A bag that cannot be used raises (`read_bag`)
or is returned as (`read_bag_folder`) a `SkippedBag` with a one-line reason: an incomplete
recording (``*.partial``), a corrupted or truncated file, no messages, a required topic missing
or of another type, too few messages, or a malformed message. Nothing in a bag stops the scan
of the others.

Times: every series is on the bag's log time (ns), converted to s since the bag's first message
(`DemonstrationRecord.start_time_ns`). Log times are one clock for all topics (the header stamps
for stamped topics in our bags, the receive times in a ``ros2 bag record`` bag); header stamps of
a user's bag could be on another clock than the receive times of the unstamped /us/features, so
they are not mixed in. Images (``/us/image``, ``/us/mask``) are counted, not decoded.
"""
from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from .bag_writer import PARTIAL_SUFFIX, BagMetadata
from .topics import FEATURE_LABELS, IMAGE_INFO_LABELS, MOMENT_LABELS, REQUIRED_TOPICS, TOPICS_BY_NAME

#: default minimum message count of each required topic
MIN_MESSAGES = 10
POSE_LABELS = ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
WRENCH_LABELS = ("fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm")
_DECODED = ("/us/features", "/us/confidence_moment", "/probe/pose", "/ft/wrench", "/joint_states", "/scan/status",
            "/sim/scenario", "/us/image_info")


class SkippedBag(ValueError):
    """A bag that cannot be used, with a one-line reason.

    Args:
        path: the bag (directory or .mcap file).
        reason: why, one line.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = " ".join(str(reason).split()) or "unknown reason"
        super().__init__(f"{self.path}: {self.reason}")


@dataclass(frozen=True)
class Series:
    """A labelled time series.

    Attributes:
        stamps: (N,) s since the bag's first message, non-decreasing.
        values: (N, k) float64.
        labels: k names, one per column.
    """

    stamps: np.ndarray
    values: np.ndarray
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.stamps)

    def column(self, label: str) -> np.ndarray:
        """(N,) values of one label (KeyError naming the labels there are)."""
        if label not in self.labels:
            raise KeyError(f"no column '{label}' (columns: {', '.join(self.labels)})")
        return self.values[:, self.labels.index(label)]


@dataclass(frozen=True)
class StatusSample:
    """One /scan/status message (diagnostic_msgs/DiagnosticStatus)."""

    stamp: float
    level: int
    name: str
    message: str
    values: dict[str, str]


@dataclass(frozen=True)
class DemonstrationRecord:
    """The decoded content of one bag.

    Attributes:
        path: the bag.
        start_time_ns: the log time all stamps are relative to.
        topic_types: topic -> ROS type name, every topic the bag holds.
        message_counts: topic -> number of messages.
        metadata: the bag-level metadata (defaults for a bag without ours, e.g. a bare .mcap).
        features: /us/features, columns by the layout labels (`FEATURE_LABELS` for our nodes).
        confidence: /us/confidence_moment, columns by the layout labels (`MOMENT_LABELS`).
        poses: /probe/pose, (N, 7) `POSE_LABELS`: position (m) and unit quaternion (x, y, z, w)
            in ``pose_frame`` (sign as recorded).
        pose_frame: the poses' frame_id.
        wrenches: /ft/wrench (N, 6) `WRENCH_LABELS` in ``wrench_frame``, None if absent.
        wrench_frame: the wrenches' frame_id ('' if none).
        joint_positions: /joint_states positions (rad), columns = joint names; None if absent.
        statuses: the /scan/status messages in order.
        scenario: the scenario JSON object (metadata first, else the last /sim/scenario), or None.
        image_info: the last /us/image_info as label -> value, or None.
        notes: what was ignored and why (optional topics of another type, ...).
    """

    path: Path
    start_time_ns: int
    topic_types: dict[str, str]
    message_counts: dict[str, int]
    metadata: BagMetadata
    features: Series
    confidence: Series
    poses: Series
    pose_frame: str
    wrenches: Series | None = None
    wrench_frame: str = ""
    joint_positions: Series | None = None
    statuses: tuple[StatusSample, ...] = ()
    scenario: dict[str, Any] | None = None
    image_info: dict[str, float] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        """The bag's name (directory name, or file stem of a bare .mcap)."""
        return self.path.stem if self.path.suffix == ".mcap" else self.path.name


def read_bag(path: str | Path, *, min_messages: int = MIN_MESSAGES) -> DemonstrationRecord:
    """Decode one bag.

    Args:
        path: a rosbag2 directory (metadata.yaml + storage) or a bare .mcap file.
        min_messages: the fewest messages each required topic (`REQUIRED_TOPICS`) must have.

    Returns:
        The record.

    Raises:
        SkippedBag: the bag cannot be used (module docstring); ``reason`` says why.
    """
    path = Path(path)
    if any(part.endswith(PARTIAL_SUFFIX) for part in path.parts):
        raise SkippedBag(path, "incomplete recording (still in a .partial directory: the recorder did not finish)")
    if not path.exists():
        raise SkippedBag(path, "no such bag")
    if _recovered(path):
        raise SkippedBag(path, "recovered from a killed recording (incomplete demonstration: kept, not trained on)")
    try:
        return _read(path, min_messages)
    except SkippedBag:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of a third-party file is this bag's reason
        raise SkippedBag(path, f"{_diagnosis(str(exc))} ({type(exc).__name__}: {exc})") from exc


def _recovered(path: Path) -> bool:
    """True for a bag `recover_partial` made (its metadata.yaml custom data says ``recovered``)."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return False
    try:
        info = yaml.safe_load(meta.read_text()) or {}
        custom = (info.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}
    except (yaml.YAMLError, UnicodeDecodeError, AttributeError):
        return False  # the storage reader says what is wrong with it
    return isinstance(custom, dict) and "recovered" in custom


def _diagnosis(error: str) -> str:
    """What a storage error means for the user."""
    if "end magic" in error:
        return "truncated bag (the MCAP file ends early: the recording was cut off)"
    if "magic is invalid" in error:
        return "corrupted bag (not an MCAP file)"
    return "unreadable bag"


def find_bags(root: str | Path) -> list[Path]:
    """Every bag under ``root``, sorted: directories holding metadata.yaml (not searched further),
    ``*.partial`` directories (incomplete recordings, so they are reported), and bare .mcap files
    outside bag directories. ``root`` itself may be a bag.

    Raises:
        FileNotFoundError: ``root`` does not exist.
        NotADirectoryError: ``root`` is a file other than a .mcap.
    """
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"no such folder: {root}")
    if root.is_file():
        if root.suffix == ".mcap":
            return [root]
        raise NotADirectoryError(f"{root} is neither a folder of bags nor a .mcap file")
    if (root / "metadata.yaml").is_file():
        return [root]
    found: list[Path] = []

    def walk(folder: Path) -> None:
        for child in sorted(folder.iterdir()):
            if child.is_dir():
                if child.name.endswith(PARTIAL_SUFFIX) or (child / "metadata.yaml").is_file():
                    found.append(child)
                else:
                    walk(child)
            elif child.suffix == ".mcap":
                found.append(child)

    walk(root)
    return found


def read_bag_folder(
    root: str | Path,
    *,
    min_messages: int = MIN_MESSAGES,
    log: Callable[[str], None] | None = None,
) -> tuple[list[DemonstrationRecord], list[SkippedBag]]:
    """Read every bag under a folder (`find_bags`).

    Args:
        root: the folder (or one bag).
        min_messages: see `read_bag`.
        log: called with one line per bag (progress), if given.

    Returns:
        (records, skipped), each in the order of `find_bags`.
    """
    bags = find_bags(root)
    records: list[DemonstrationRecord] = []
    skipped: list[SkippedBag] = []
    for i, bag in enumerate(bags, 1):
        try:
            record = read_bag(bag, min_messages=min_messages)
        except SkippedBag as skip:
            skipped.append(skip)
            if log:
                log(f"[{i}/{len(bags)}] skipped {bag}: {skip.reason}")
            continue
        records.append(record)
        if log:
            log(f"[{i}/{len(bags)}] read {bag}: {len(record.features)} feature samples, {len(record.poses)} poses")
    return records, skipped


# --- decoding -----------------------------------------------------------------------------------
def _read(path: Path, min_messages: int) -> DemonstrationRecord:
    with AnyReader([path]) as reader:
        topic_types = {name: info.msgtype for name, info in reader.topics.items()}
        expected = {name: info.msgcount for name, info in reader.topics.items()}
        if reader.message_count == 0 or not any(expected.values()):
            raise SkippedBag(path, "empty bag (no messages)")
        missing = [t for t in REQUIRED_TOPICS if t not in topic_types]
        if missing:
            raise SkippedBag(path, f"missing required topic(s) {', '.join(missing)}")
        notes: list[str] = []
        decode: list[str] = []
        for topic in _DECODED:
            if topic not in topic_types:
                continue
            want = TOPICS_BY_NAME[topic].msgtype
            if topic_types[topic] != want:
                if topic in REQUIRED_TOPICS:
                    raise SkippedBag(path, f"{topic} has type {topic_types[topic]}, expected {want}")
                notes.append(f"ignored {topic}: type {topic_types[topic]}, expected {want}")
                continue
            decode.append(topic)
        few = [f"{t} has {expected[t]}" for t in REQUIRED_TOPICS if expected[t] < min_messages]
        if few:
            raise SkippedBag(path, f"too few messages: {', '.join(few)} (at least {min_messages} needed)")

        t0 = int(reader.start_time)
        messages: dict[str, list[tuple[float, Any]]] = {t: [] for t in decode}
        connections = [c for c in reader.connections if c.topic in messages]
        read_counts = dict.fromkeys(topic_types, 0)
        for conn, stamp, raw in reader.messages(connections=connections):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001
                raise SkippedBag(path, f"{conn.topic} message {read_counts[conn.topic]} does not decode "
                                       f"({type(exc).__name__}: {exc})") from exc
            messages[conn.topic].append(((stamp - t0) * 1e-9, msg))
            read_counts[conn.topic] += 1
        short = [f"{t}: {read_counts[t]} of {expected[t]}" for t in decode if read_counts[t] < expected[t]]
        if short:
            raise SkippedBag(path, f"truncated: read fewer messages than the bag lists ({'; '.join(short)})")

        custom = getattr(getattr(reader.readers[0], "storage", None), "metadata", None)
        metadata = BagMetadata.from_custom_data(getattr(custom, "custom", None))

    poses, pose_frame = _poses(path, messages["/probe/pose"])
    wrenches, wrench_frame = _wrenches(path, messages.get("/ft/wrench", []))
    joints, joint_note = _joints(messages.get("/joint_states", []))
    if joint_note:
        notes.append(joint_note)
    scenario = _scenario(metadata, messages.get("/sim/scenario", []), notes)
    info = None
    if messages.get("/us/image_info"):
        info_series = _labelled(path, "/us/image_info", messages["/us/image_info"][-1:], IMAGE_INFO_LABELS)
        info = {label: float(v) for label, v in zip(info_series.labels, info_series.values[-1], strict=True)}
    return DemonstrationRecord(
        path=path, start_time_ns=t0, topic_types=topic_types, message_counts=expected, metadata=metadata,
        features=_labelled(path, "/us/features", messages["/us/features"], FEATURE_LABELS),
        confidence=_labelled(path, "/us/confidence_moment", messages["/us/confidence_moment"], MOMENT_LABELS),
        poses=poses, pose_frame=pose_frame, wrenches=wrenches, wrench_frame=wrench_frame, joint_positions=joints,
        statuses=tuple(_status(stamp, msg) for stamp, msg in messages.get("/scan/status", [])),
        scenario=scenario, image_info=info, notes=tuple(notes))


def _labelled(path: Path, topic: str, items: Sequence[tuple[float, Any]], default: Sequence[str]) -> Series:
    """A Float32MultiArray stream: columns named by the first dimension's comma-separated label, or
    ``default`` for an unlabelled layout of that length; every message must have the same layout."""
    labels: tuple[str, ...] | None = None
    rows = []
    for i, (_, msg) in enumerate(items):
        data = np.asarray(msg.data, dtype=np.float64).ravel()
        dims = list(msg.layout.dim)
        text = dims[0].label if dims else ""
        these = tuple(part.strip() for part in text.split(",")) if text else tuple(default)
        if len(these) != data.size:
            raise SkippedBag(path, f"{topic} message {i} has {data.size} values for labels {','.join(these)}")
        if labels is None:
            labels = these
        elif these != labels:
            raise SkippedBag(path, f"{topic} message {i} has labels {','.join(these)}, earlier {','.join(labels)}")
        if not np.all(np.isfinite(data)):
            raise SkippedBag(path, f"{topic} message {i} has non-finite values {data.tolist()}")
        rows.append(data)
    if labels is None:
        raise SkippedBag(path, f"{topic} has no messages")
    return Series(np.array([s for s, _ in items]), np.vstack(rows), labels)


def _poses(path: Path, items: Sequence[tuple[float, Any]]) -> tuple[Series, str]:
    frames = {msg.header.frame_id for _, msg in items}
    if len(frames) > 1:
        raise SkippedBag(path, f"/probe/pose in several frames: {', '.join(sorted(frames))}")
    rows = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x,
                      m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w] for _, m in items], float)
    norms = np.linalg.norm(rows[:, 3:], axis=1)
    bad = np.flatnonzero(~np.all(np.isfinite(rows), axis=1) | ~(norms > 1e-9))
    if bad.size:
        raise SkippedBag(path, f"/probe/pose message {bad[0]} is not a valid pose ({rows[bad[0]].tolist()})")
    rows[:, 3:] /= norms[:, None]
    return Series(np.array([s for s, _ in items]), rows, POSE_LABELS), frames.pop()


def _wrenches(path: Path, items: Sequence[tuple[float, Any]]) -> tuple[Series | None, str]:
    if not items:
        return None, ""
    rows = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.y,
                      m.wrench.torque.z] for _, m in items], float)
    frames = sorted({m.header.frame_id for _, m in items})
    return Series(np.array([s for s, _ in items]), rows, WRENCH_LABELS), ",".join(frames)


def _joints(items: Sequence[tuple[float, Any]]) -> tuple[Series | None, str]:
    """Joint positions when every message names the same joints with one position each."""
    if not items:
        return None, ""
    names = tuple(items[0][1].name)
    if not names or any(tuple(m.name) != names or len(m.position) != len(names) for _, m in items):
        return None, "ignored /joint_states: the joint names or position counts change between messages"
    rows = np.array([np.asarray(m.position, dtype=np.float64) for _, m in items])
    return Series(np.array([s for s, _ in items]), rows, names), ""


def _status(stamp: float, msg: Any) -> StatusSample:
    level = msg.level if isinstance(msg.level, int) else int.from_bytes(bytes(msg.level), "little")
    return StatusSample(stamp=stamp, level=int(level), name=str(msg.name), message=str(msg.message),
                        values={str(kv.key): str(kv.value) for kv in msg.values})


def _scenario(metadata: BagMetadata, items: Iterable[tuple[float, Any]], notes: list[str]) -> dict[str, Any] | None:
    """The metadata's scenario JSON, else the last /sim/scenario that is a JSON object."""
    texts = ([metadata.scenario_json] if metadata.scenario_json else []) + [m.data for _, m in reversed(list(items))]
    for text in texts:
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            notes.append("ignored a /sim/scenario message that is not JSON")
            continue
        if isinstance(value, dict):
            return value
    return None

