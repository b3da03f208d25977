"""The image-to-target latency on the wall clock, seen from outside the navigator.

The navigator's own ``image_latency_s`` diagnostic reads its node clock, which cannot see a message
waiting in its queue behind its other callbacks. `WallLatencyProbe` measures the same path with the
middleware's write times instead: each message's ``source_timestamp`` (the publisher's wall clock at
the write, ns; one machine, one clock) is read from rclpy's message info. For every decision on
/scan/status that names a new image (``image_stamp_s``, state ``scanning``), the latency is the write
of the target pose published just before that status (same callback) minus the sim's write of that
image. It holds everything between: the image's transport, segmentation, the features' transport,
the navigator's queue and compute. The probe's own delays do not count (write times, not arrivals).
"""
from __future__ import annotations

import bisect
import struct
import threading
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Image

from us_common.ros import qos

from ..graph_client import GraphClient
from .graph import NAVIGATOR



def image_stamp_ns(serialized: bytes) -> int:
    """The header stamp (ns) of a serialized sensor_msgs/Image (CDR, either byte order)."""
    if len(serialized) < 12:
        raise ValueError(f"{len(serialized)} bytes: too short for a stamped message")
    order = "<" if serialized[1] & 1 else ">"  # encapsulation kind: odd = little endian
    sec, nanosec = struct.unpack_from(order + "iI", serialized, 4)
    return sec * 1_000_000_000 + nanosec


@dataclass
class Observed:
    """Write times (ns, wall clock) of what the probe saw.

    Attributes:
        images: image stamp (ns) -> the sim's write of it.
        targets: writes of /scan/target_pose, in arrival order.
        decisions: (write of the /scan/status, the stamp of its image in ns), for each scanning
            decision on a new image.
    """

    images: dict[int, int] = field(default_factory=dict)
    targets: list[int] = field(default_factory=list)
    decisions: list[tuple[int, int]] = field(default_factory=list)


def latencies_s(observed: Observed) -> np.ndarray:
    """The wall-clock image-to-target latency (s) of each decision whose image and target were seen.

    The target of a decision is the last target written at or before its status.
    """
    targets = sorted(observed.targets)
    out = []
    for status_ns, image_ns in observed.decisions:
        written = observed.images.get(image_ns)
        k = bisect.bisect_right(targets, status_ns)
        if written is None or k == 0 or targets[k - 1] < written:
            continue
        out.append((targets[k - 1] - written) * 1e-9)
    return np.array(out, float)


class WallLatencyProbe:
    """A `GraphClient` recording `Observed`; use as a context manager.

    `take` returns what was seen since the last `take` and starts afresh (one window per scan).
    """

    def __init__(self, name: str = "wall_latency_probe") -> None:
        self.client = GraphClient(name)
        self._lock = threading.Lock()
        self._observed = Observed()
        self._last_image_ns: int | None = None
        self.client.watch(Image, "/us/image", qos.SENSOR, self._on_image, raw=True)
        self.client.watch(PoseStamped, "/scan/target_pose", qos.RELIABLE, self._on_target)
        self.client.watch(DiagnosticStatus, "/scan/status", qos.RELIABLE, self._on_status)

    def _on_image(self, serialized: bytes, info: dict) -> None:
        with self._lock:
            self._observed.images[image_stamp_ns(serialized)] = info["source_timestamp"]

    def _on_target(self, _msg: PoseStamped, info: dict) -> None:
        with self._lock:
            self._observed.targets.append(info["source_timestamp"])

    def _on_status(self, msg: DiagnosticStatus, info: dict) -> None:
        if msg.name != NAVIGATOR:
            return
        values = {kv.key: kv.value for kv in msg.values}
        try:
            image_ns = round(float(values.get("image_stamp_s", "nan")) * 1e9)
        except (ValueError, OverflowError):  # nan
            return
        with self._lock:
            if values.get("state") == "scanning" and image_ns != self._last_image_ns:
                self._last_image_ns = image_ns
                self._observed.decisions.append((info["source_timestamp"], image_ns))

    def take(self) -> Observed:
        """What was seen since the last call."""
        with self._lock:
            observed, self._observed = self._observed, Observed()
        return observed

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> "WallLatencyProbe":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
