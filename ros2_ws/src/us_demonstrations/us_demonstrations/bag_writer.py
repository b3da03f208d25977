"""Write one demonstration as a rosbag2 MCAP bag (the `rosbags` library, format version 9).

A recorder gives the writer either the serialized CDR bytes an rclpy raw subscription delivers
(`BagWriter.write_serialized`) or rosbags message objects (`BagWriter.write_message`, for tests
and synthetic bags). Every connection stores the publisher's QoS profile of the topic contract
(`us_demonstrations.topics`) in the bag's ``offered_qos_profiles``, so ``ros2 bag play`` replays
with matching QoS; the message definitions come from the ROS 2 Jazzy typestore, so
``AnyReader``, ``ros2 bag`` and Foxglove decode the bag without any message package.

Completion and crashes: while recording, the bag is written in ``DIR/<name>.partial/`` as a
sequence of segments, each a complete rosbag2 bag of ``segment_s`` (1 s) of log time
(``segments/000000``, ``000001``, ...): a segment is closed (its MCAP footer and metadata written)
before the next opens, so a recorder killed or crashing mid-way loses only the segment it was
writing, at most the last ``segment_s``; ``AnyReader([segment, ...])`` reads the closed ones as they
are. `BagWriter.close` merges the segments into one MCAP file in ``DIR/<name>/`` (one rename).
`us_demonstrations.bag_reader` skips a ``.partial`` as an incomplete recording; `recover_partial`
(which `BagWriter.open` runs on a stale ``<name>.partial`` of an earlier killed run) merges its
closed segments into ``DIR/<name>.recovered/``, a complete bag marked ``recovered`` that the
reader skips for training but that nothing deletes.

Timestamps (the bag's log time, ns): with ``stamp_source="header"`` (default) a message whose type
starts with a std_msgs/Header is logged at its header stamp (the sim time when the publisher
runs on sim time), any other message (and a header stamp of exactly 0) at the receive time the
caller gives; with ``stamp_source="receive"`` always at the receive time. Within a topic the log
time never goes backwards: a message that would is logged at the topic's previous log time
instead (it is kept, its payload and header are unchanged) and counted in `BagWriter.clamped`,
which the bag's metadata also holds (``stamps.clamped``).

Bag-level metadata (rosbag2 ``custom_data``, all strings): see `BagMetadata`.
"""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import metadata as importlib_metadata
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import yaml
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .topics import QosKind, TopicSpec, bag_qos, recorded_topics, topic_spec

#: the typestore whose definitions and hashes the bags carry (the project runs ROS 2 Jazzy)
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: rosbag2 metadata format version written (Jazzy reads 9)
BAG_VERSION = 9
#: suffix of the directory a bag is written in until it is complete
PARTIAL_SUFFIX = ".partial"
#: suffix of the complete bag `recover_partial` makes of a killed recording's closed segments
RECOVERED_SUFFIX = ".recovered"
#: log time (s) of one segment of a bag being written: what a killed recorder loses at most
SEGMENT_S = 1.0
_SEGMENTS = "segments"
#: value of the ``us_demonstrations.format`` custom-data key
FORMAT_VERSION = "1"
StampSource = Literal["header", "receive"]

_KEY_FORMAT = "us_demonstrations.format"
_KEY_NAME = "scenario.name"
_KEY_INDEX = "scenario.index"
_KEY_JSON = "scenario.json"
_KEY_VERSION = "software.version"
_KEY_RECORDED_BY = "recorded_by"
_KEY_STAMP_SOURCE = "stamps.source"
_KEY_CLAMPED = "stamps.clamped"
_KEY_RECOVERED = "recovered"
_RESERVED = {_KEY_FORMAT, _KEY_NAME, _KEY_INDEX, _KEY_JSON, _KEY_VERSION, _KEY_RECORDED_BY, _KEY_STAMP_SOURCE,
             _KEY_CLAMPED, _KEY_RECOVERED}


@lru_cache(maxsize=1)
def software_version() -> str:
    """The software version recorded in bags: ``git describe --always --dirty`` of the checkout this
    module lives in, else the installed package version, else ``"unknown"``."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=10, check=False)
        if out.returncode == 0 and out.stdout.strip():
            return "git " + out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return "us_demonstrations " + importlib_metadata.version("us_demonstrations")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class BagMetadata:
    """What a bag says about itself (rosbag2 ``custom_data``).

    Attributes:
        scenario_name: the scenario's name ('' if unknown), key ``scenario.name``.
        scenario_index: its index in the scenario file (None if none), key ``scenario.index``.
        scenario_json: the scenario's JSON object as text ('' if none), key ``scenario.json``.
        software_version: key ``software.version``; '' = `software_version()` at write time.
        recorded_by: who or what recorded it, e.g. ``"usscan record (clinician_node)"``.
        extra: further string pairs (keys must not collide with the ones above).
    """

    scenario_name: str = ""
    scenario_index: int | None = None
    scenario_json: str = ""
    software_version: str = ""
    recorded_by: str = ""
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.scenario_json:
            try:
                json.loads(self.scenario_json)
            except json.JSONDecodeError as exc:
                raise ValueError(f"scenario_json is not JSON: {exc}") from None
        if self.scenario_index is not None and (isinstance(self.scenario_index, bool)
                                                or not isinstance(self.scenario_index, int)
                                                or self.scenario_index < 0):
            raise ValueError(f"scenario_index must be a non-negative int or None, got {self.scenario_index!r}")
        for key, value in self.extra.items():
            if key in _RESERVED or not isinstance(key, str) or not isinstance(value, str):
                raise ValueError(f"extra metadata needs str keys (not {sorted(_RESERVED)}) and str values, "
                                 f"got {key!r}: {value!r}")

    def to_custom_data(self) -> dict[str, str]:
        """The custom_data mapping written to the bag (empty fields left out)."""
        data = {_KEY_FORMAT: FORMAT_VERSION, _KEY_VERSION: self.software_version or software_version()}
        if self.scenario_name:
            data[_KEY_NAME] = self.scenario_name
        if self.scenario_index is not None:
            data[_KEY_INDEX] = str(self.scenario_index)
        if self.scenario_json:
            data[_KEY_JSON] = self.scenario_json
        if self.recorded_by:
            data[_KEY_RECORDED_BY] = self.recorded_by
        data.update(self.extra)
        return data

    @classmethod
    def from_custom_data(cls, data: Mapping[str, str] | None) -> BagMetadata:
        """Parse a bag's custom_data (any bag: unknown keys go to ``extra``, bad values are dropped
        to their defaults rather than failing, since a user's bag may use these keys otherwise)."""
        data = dict(data or {})
        index_text = data.get(_KEY_INDEX, "")
        index = int(index_text) if index_text.isdigit() else None
        scenario_json = data.get(_KEY_JSON, "")
        try:
            json.loads(scenario_json or "{}")
        except json.JSONDecodeError:
            scenario_json = ""
        return cls(scenario_name=data.get(_KEY_NAME, ""), scenario_index=index, scenario_json=scenario_json,
                   software_version=data.get(_KEY_VERSION, ""), recorded_by=data.get(_KEY_RECORDED_BY, ""),
                   extra={k: v for k, v in data.items() if k not in _RESERVED and isinstance(v, str)})


def cdr_header_stamp_ns(data: bytes | memoryview) -> int:
    """The header stamp (ns) of a serialized CDR message whose type starts with std_msgs/Header.

    Args:
        data: the CDR bytes (4-byte encapsulation header, then the message: int32 sec, uint32 nanosec).

    Returns:
        sec * 1e9 + nanosec.

    Raises:
        ValueError: fewer than 12 bytes or an unknown encapsulation.
    """
    raw = bytes(data[:12])
    if len(raw) < 12:
        raise ValueError(f"a stamped CDR message needs at least 12 bytes, got {len(raw)}")
    if raw[0] != 0 or raw[1] not in (0, 1):
        raise ValueError(f"unknown CDR encapsulation {raw[:2].hex()}")
    sec, nanosec = struct.unpack("<iI" if raw[1] == 1 else ">iI", raw[4:12])
    return sec * 1_000_000_000 + nanosec


class BagWriter:
    """Writes one demonstration as a rosbag2 MCAP bag, moved into place only by `close`.

    The partial-bag scheme, the log-time rule and the QoS stored per connection are in the module
    docstring.

    Use as a context manager (closes on success, aborts on an exception)::

        with BagWriter(out_dir, "demo_000", metadata=BagMetadata(scenario_name="s0")) as bag:
            bag.write_serialized("/us/features", raw_bytes, receive_time_ns)
        bag.path   # out_dir / "demo_000", complete

    Args:
        out_dir: the folder the bag goes in (created if missing).
        name: the bag's name (a plain directory name).
        topics: the topics the bag may hold, as names of the contract or `TopicSpec` (for a topic
            outside the contract); default: every recorded topic, images included. Each gets its
            connection at open, so a topic without messages still appears (with count 0).
        metadata: the bag-level metadata (it can be replaced until close, `set_metadata`).
        stamp_source: "header" or "receive" (module docstring).
        segment_s: log time (s) of one segment (module docstring): at most this is lost to a kill.

    Raises:
        ValueError: a bad name, unknown topic or stamp source, or a bag of that name already there.
    """

    def __init__(
        self,
        out_dir: str | Path,
        name: str,
        *,
        topics: Iterable[str | TopicSpec] | None = None,
        metadata: BagMetadata | None = None,
        stamp_source: StampSource = "header",
        segment_s: float = SEGMENT_S,
    ) -> None:
        if not name or "/" in name or name in (".", "..") or name.endswith(PARTIAL_SUFFIX):
            raise ValueError(f"bag name must be a plain directory name not ending in {PARTIAL_SUFFIX}, got {name!r}")
        if stamp_source not in ("header", "receive"):
            raise ValueError(f"stamp_source must be 'header' or 'receive', got {stamp_source!r}")
        if not segment_s > 0:
            raise ValueError(f"segment_s must be > 0, got {segment_s!r}")
        specs = [spec if isinstance(spec, TopicSpec) else topic_spec(spec)
                 for spec in (recorded_topics() if topics is None else topics)]
        if not specs:
            raise ValueError("a bag needs at least one topic")
        if len({spec.name for spec in specs}) != len(specs):
            raise ValueError(f"duplicate topics in {[spec.name for spec in specs]}")
        for spec in specs:
            if spec.msgtype not in TYPESTORE.fielddefs:
                raise ValueError(f"{spec.name}: type {spec.msgtype} is not in the Jazzy typestore")
        self.path = Path(out_dir) / name
        self.partial_path = Path(out_dir) / (name + PARTIAL_SUFFIX)
        if self.path.exists():
            raise ValueError(f"{self.path} exists already, not overwriting")
        self.metadata = metadata if metadata is not None else BagMetadata()
        self.stamp_source: StampSource = stamp_source
        self._specs = {spec.name: spec for spec in specs}
        self._segment_ns = round(segment_s * 1e9)
        self._segment_start_ns: int | None = None  # log time the open segment began at
        self._segments: list[Path] = []
        self._writer: Writer | None = None
        self._connections: dict[str, Connection] = {}
        self._last_ns: dict[str, int] = {}
        self.counts: dict[str, int] = {spec.name: 0 for spec in specs}
        self.clamped: dict[str, int] = {spec.name: 0 for spec in specs}
        self._closed = False

    # --- life cycle -----------------------------------------------------------------------------
    def open(self) -> BagWriter:
        """Create ``<name>.partial`` with its first segment; returns self.

        A stale ``<name>.partial`` (an earlier recording of this name was killed) is first recovered
        (`recover_partial`) into ``<name>.recovered``, or removed if it holds no closed segment.
        """
        if self._writer is not None or self._closed:
            raise ValueError(f"{self.path}: the writer was opened already")
        if self.partial_path.exists():
            recover_partial(self.partial_path)
        self.partial_path.mkdir(parents=True)
        self._open_segment()
        return self

    def _open_segment(self) -> None:
        path = self.partial_path / _SEGMENTS / f"{len(self._segments):06d}"
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer, self._connections = _open_writer(path, self._specs.values())
        self._segments.append(path)
        self._segment_start_ns = None

    def _close_segment(self) -> None:
        writer, self._writer = self._require_open(), None
        self._write_custom_data(writer)
        writer.close()

    def set_metadata(self, metadata: BagMetadata) -> None:
        """Replace the bag-level metadata (written at close)."""
        self.metadata = metadata

    def close(self) -> Path:
        """Write the index and metadata, then move the bag to its final path.

        Returns:
            The complete bag's directory (``out_dir / name``).
        """
        self._close_segment()
        self._closed = True
        if self.path.exists():
            raise ValueError(f"{self.path} appeared while recording; the bag stays in {self.partial_path}")
        merged = _merge(self._segments, self.partial_path / self.path.name, self._specs.values(),
                        self._custom_data())
        merged.rename(self.path)
        shutil.rmtree(self.partial_path)
        return self.path

    def _custom_data(self) -> dict[str, str]:
        custom = self.metadata.to_custom_data()
        custom[_KEY_STAMP_SOURCE] = self.stamp_source
        custom[_KEY_CLAMPED] = json.dumps({k: v for k, v in self.clamped.items() if v})
        return custom

    def _write_custom_data(self, writer: Writer) -> None:
        for key, value in self._custom_data().items():
            writer.set_custom_data(key, value)

    def abort(self) -> None:
        """Stop without completing: the storage is closed and ``<name>.partial`` stays (skipped by readers)."""
        writer, self._writer, self._closed = self._writer, None, True
        if writer is not None:
            writer.abort()

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # --- writing --------------------------------------------------------------------------------
    def write_serialized(self, topic: str, data: bytes | memoryview, receive_time_ns: int | None = None) -> int:
        """Write one serialized CDR message (what ``create_subscription(..., raw=True)`` delivers).

        Args:
            topic: a topic of this bag.
            data: the CDR bytes.
            receive_time_ns: the receive time on the recorder's clock (ns); needed unless the
                message's header stamp is used (module docstring).

        Returns:
            The log time written (ns).

        Raises:
            ValueError: unknown topic, writer not open, no usable time, or a bad stamped message.
        """
        writer = self._require_open()
        spec = self._spec(topic)
        stamp = cdr_header_stamp_ns(data) if spec.has_header and self.stamp_source == "header" else 0
        if stamp <= 0:
            if receive_time_ns is None:
                raise ValueError(f"{topic}: no header stamp to use, a receive time is needed")
            stamp = int(receive_time_ns)
        if stamp < 0:
            raise ValueError(f"{topic}: negative time {stamp} ns")
        last = self._last_ns.get(topic)
        if last is not None and stamp < last:
            stamp = last
            self.clamped[topic] += 1
        if self._segment_start_ns is None:
            self._segment_start_ns = stamp
        elif stamp - self._segment_start_ns >= self._segment_ns:  # close this second, start the next
            self._close_segment()
            self._open_segment()
            self._segment_start_ns = stamp
            writer = self._require_open()
        writer.write(self._connections[topic], stamp, data)
        self._last_ns[topic] = stamp
        self.counts[topic] += 1
        return stamp

    def write_message(self, topic: str, msg: Any, receive_time_ns: int | None = None) -> int:
        """Serialize a rosbags message object (of `TYPESTORE`) and write it (see `write_serialized`).

        Args:
            topic: a topic of this bag.
            msg: the message, of the topic's type.
            receive_time_ns: the receive time on the recorder's clock (ns); needed unless the message's
                header stamp is used.

        Returns:
            The log time written (ns).

        Raises:
            ValueError: the message is not of the topic's type (and as for `write_serialized`).
        """
        spec = self._spec(topic)
        if getattr(msg, "__msgtype__", None) != spec.msgtype:
            raise ValueError(f"{topic} holds {spec.msgtype}, got {getattr(msg, '__msgtype__', type(msg).__name__)}")
        return self.write_serialized(topic, TYPESTORE.serialize_cdr(msg, spec.msgtype), receive_time_ns)

    def _spec(self, topic: str) -> TopicSpec:
        try:
            return self._specs[topic]
        except KeyError:
            raise ValueError(f"{topic} is not a topic of this bag ({', '.join(self._specs)})") from None

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise ValueError(f"{self.path}: the writer is not open")
        return self._writer


def _open_writer(path: Path, specs: Iterable[TopicSpec]) -> tuple[Writer, dict[str, Connection]]:
    """An open MCAP writer at ``path`` with a connection per topic (QoS of the contract)."""
    writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections = {spec.name: writer.add_connection(spec.name, spec.msgtype, typestore=TYPESTORE,
                                                    offered_qos_profiles=[bag_qos(spec.qos)])
                   for spec in specs}
    return writer, connections


def _merge(segments: Iterable[Path], path: Path, specs: Iterable[TopicSpec], custom: Mapping[str, str]) -> Path:
    """One bag at ``path`` holding the messages of the closed ``segments`` in order, and ``custom``."""
    writer, connections = _open_writer(path, specs)
    try:
        for segment in segments:
            with Reader(segment) as reader:
                for connection, stamp, data in reader.messages():
                    writer.write(connections[connection.topic], stamp, data)
        for key, value in custom.items():
            writer.set_custom_data(key, value)
    except BaseException:
        writer.close()
        shutil.rmtree(path, ignore_errors=True)
        raise
    writer.close()
    return path


def recover_partial(partial_path: str | Path) -> Path | None:
    """Make a complete bag of what a killed recording left: the closed segments of ``<name>.partial``.

    The segment that was being written when the recorder died is dropped (at most `SEGMENT_S` of
    log time). The bag goes to ``<name>.recovered`` next to it (``.recovered-2``, ... if taken), with
    the segments' metadata and ``recovered`` set; the ``.partial`` is removed afterwards.

    Args:
        partial_path: the ``<name>.partial`` directory.

    Returns:
        The recovered bag, or None when the partial held no closed segment (it is removed).

    Raises:
        ValueError: not a ``.partial`` directory.
    """
    partial_path = Path(partial_path)
    if not partial_path.name.endswith(PARTIAL_SUFFIX) or not partial_path.is_dir():
        raise ValueError(f"{partial_path}: not a {PARTIAL_SUFFIX} directory of a bag being written")
    closed = sorted(p for p in (partial_path / _SEGMENTS).glob("*") if (p / "metadata.yaml").is_file())
    if not closed:
        shutil.rmtree(partial_path)
        return None
    info = yaml.safe_load((closed[-1] / "metadata.yaml").read_text()).get("rosbag2_bagfile_information", {})
    custom = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
    with Reader(closed[-1]) as reader:
        specs = [_spec_of(c) for c in reader.connections]
    custom[_KEY_RECOVERED] = (f"the recorder was killed: {len(closed)} closed segment(s) of {SEGMENT_S:g} s kept, "
                              f"the one being written dropped")
    name = partial_path.name[:-len(PARTIAL_SUFFIX)]
    target = partial_path.parent / f"{name}{RECOVERED_SUFFIX}"
    k = 2
    while target.exists():
        target, k = partial_path.parent / f"{name}{RECOVERED_SUFFIX}-{k}", k + 1
    merged = _merge(closed, partial_path / f"{name}.merge", specs, custom)
    merged.rename(target)
    shutil.rmtree(partial_path)
    return target


def _spec_of(connection: Connection) -> TopicSpec:
    """The topic spec of a bag connection: the contract's, or one of its type with the contract's default QoS."""
    try:
        return topic_spec(connection.topic)
    except ValueError:
        return TopicSpec(connection.topic, connection.msgtype, QosKind.RELIABLE, False, False, False, "")
