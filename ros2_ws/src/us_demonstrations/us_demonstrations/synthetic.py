"""Synthetic demonstration bags: a fake scan written through `BagWriter`, for tests and dry runs.

The fake scan (not a physical model): the probe rests at its start pose for ``rest_s``, then
slides ``travel_m`` along its own x axis (plus a small drift across, along y) with a
minimum-jerk progress s(t) in [0, 1] over ``motion_s``, turning slowly about its beam (z), then
rests again. The seroma's lateral centroid goes from ``lateral_start_m`` to 0 with s (centred at
the end of the motion), its area grows, its depth changes a little, the confidence moment
follows s. The clinician's /scan/status says ``centred = false`` during the motion and
``centred = true`` from the end of the motion on. Each stream has its own rate; every stamped
message carries its sim time, the unstamped ones are logged at the time they would be published.
"""
from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .bag_writer import TYPESTORE, BagMetadata, BagWriter
from .topics import CENTRED_KEY, FEATURE_LABELS, IMAGE_INFO_LABELS, MOMENT_LABELS, recorded_topics

_T = TYPESTORE.types


def min_jerk(x: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 10 x^3 - 15 x^4 + 6 x^5 of x clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


def write_synthetic_demonstration(
    out_dir: str | Path,
    name: str,
    *,
    seed: int = 0,
    rest_s: float = 0.3,
    motion_s: float = 3.0,
    end_rest_s: float = 0.5,
    image_rate_hz: float = 30.0,
    confidence_rate_hz: float | None = None,
    state_rate_hz: float = 100.0,
    lateral_start_m: float = 0.010,
    travel_m: float = 0.020,
    start_position_m: tuple[float, float, float] = (0.45, 0.05, 0.20),
    start_rotvec_rad: tuple[float, float, float] = (np.pi, 0.0, 0.3),
    centred_status: bool | None = True,
    images: bool = False,
    omit_topics: Iterable[str] = (),
    start_time_ns: int = 5_000_000_000,
) -> Path:
    """Write one fake demonstration bag (module docstring).

    Args:
        out_dir: the folder; the bag is ``out_dir / name``.
        name: the bag name.
        seed: varies the amplitudes a little (reproducible).
        rest_s, motion_s, end_rest_s: rest before, motion, rest after (s).
        image_rate_hz: /us/features rate (and /us/image, /us/mask with ``images``).
        confidence_rate_hz: /us/confidence_moment rate; None = the image rate.
        state_rate_hz: /probe/pose, /ft/wrench, /joint_states rate.
        lateral_start_m: the seroma's lateral centroid at the start (m).
        travel_m: probe travel along its x axis (m).
        start_position_m: start position in world (m).
        start_rotvec_rad: start orientation (rotation vector, world).
        centred_status: True: status centred false then true; False: always false; None: no
            /scan/status messages at all (a user's bag: the feature rule finds the end).
        images: also write /us/image and /us/mask (16 x 16 mono8).
        omit_topics: topics to leave out (for bags that miss something).
        start_time_ns: sim time of the first sample (ns).

    Returns:
        The bag's path.
    """
    rng = np.random.default_rng(seed)
    lateral0 = lateral_start_m * rng.uniform(0.8, 1.2)
    travel = travel_m * rng.uniform(0.8, 1.2)
    drift = rng.uniform(-0.002, 0.002)
    turn = rng.uniform(-0.1, 0.1)
    area0, area1 = 40e-6 * rng.uniform(0.8, 1.2), 120e-6 * rng.uniform(0.8, 1.2)
    depth0 = 0.020 * rng.uniform(0.8, 1.2)
    total = rest_s + motion_s + end_rest_s
    omit = set(omit_topics)
    topics = [spec for spec in recorded_topics(images) if spec.name not in omit]
    rot0 = Rotation.from_rotvec(start_rotvec_rad)
    p0 = np.asarray(start_position_m, dtype=float)

    def progress(t: float) -> float:
        return float(min_jerk(np.asarray((t - rest_s) / motion_s)))

    def ns(t: float) -> int:
        return start_time_ns + int(round(t * 1e9))

    def header(t: float, frame: str):  # noqa: ANN202 - a rosbags message
        return _T["std_msgs/msg/Header"](stamp=_T["builtin_interfaces/msg/Time"](sec=ns(t) // 10**9,
                                                                                nanosec=ns(t) % 10**9), frame_id=frame)

    def labelled(labels: tuple[str, ...], values: list[float]):  # noqa: ANN202
        dim = _T["std_msgs/msg/MultiArrayDimension"](label=",".join(labels), size=len(labels), stride=len(labels))
        layout = _T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0)
        return _T["std_msgs/msg/Float32MultiArray"](layout=layout, data=np.asarray(values, dtype=np.float32))

    events: list[tuple[float, int, str, object]] = []   # (time, order, topic, message)
    scenario = {"name": name, "synthetic": True, "seed": seed}
    events.append((0.0, 0, "/sim/scenario", _T["std_msgs/msg/String"](data=json.dumps(scenario))))
    events.append((0.0, 0, "/us/image_info", labelled(IMAGE_INFO_LABELS, [2e-4, 2e-4])))
    for t in np.arange(0.0, total + 1e-9, 1.0 / state_rate_hz):
        s = progress(t)
        offset = np.array([travel * s, drift * s, 0.0])
        position = p0 + rot0.apply(offset)
        quat = (rot0 * Rotation.from_rotvec([0.0, 0.0, turn * s])).as_quat()
        pose = _T["geometry_msgs/msg/Pose"](
            position=_T["geometry_msgs/msg/Point"](x=position[0], y=position[1], z=position[2]),
            orientation=_T["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]))
        events.append((t, 1, "/probe/pose", _T["geometry_msgs/msg/PoseStamped"](header=header(t, "world"), pose=pose)))
        vec = _T["geometry_msgs/msg/Vector3"]
        wrench = _T["geometry_msgs/msg/Wrench"](force=vec(x=0.0, y=0.0, z=-5.0 - s), torque=vec(x=0.0, y=0.0, z=0.0))
        events.append((t, 1, "/ft/wrench", _T["geometry_msgs/msg/WrenchStamped"](header=header(t, "probe"),
                                                                                  wrench=wrench)))
        joints = np.linspace(-0.5, 0.5, 7) + 0.1 * s
        events.append((t, 1, "/joint_states", _T["sensor_msgs/msg/JointState"](
            header=header(t, ""), name=[f"panda_joint{i}" for i in range(1, 8)], position=joints,
            velocity=np.zeros(7), effort=np.zeros(7))))
    for t in np.arange(0.0, total + 1e-9, 1.0 / image_rate_hz):
        s = progress(t)
        values = [area0 + (area1 - area0) * s, lateral0 * (1.0 - s), depth0 + 0.002 * s, 1.0]
        events.append((t + 0.002, 2, "/us/features", labelled(FEATURE_LABELS, values)))
        if images:
            pixels = np.full(256, int(255 * s), dtype=np.uint8)
            for topic in ("/us/image", "/us/mask"):
                events.append((t, 1, topic, _T["sensor_msgs/msg/Image"](
                    header=header(t, "probe"), height=16, width=16, encoding="mono8", is_bigendian=0, step=16,
                    data=pixels)))
    for t in np.arange(0.0, total + 1e-9, 1.0 / (confidence_rate_hz or image_rate_hz)):
        s = progress(t)
        events.append((t + 0.004, 2, "/us/confidence_moment", labelled(MOMENT_LABELS, [1e7 * (1 + s), 0.1 + 0.02 * s,
                                                                                        0.5 + 0.1 * s])))
    if centred_status is not None:
        level = _T["diagnostic_msgs/msg/DiagnosticStatus"].OK
        for t in np.arange(0.0, total + 1e-9, 0.1):
            centred = bool(centred_status) and t >= rest_s + motion_s
            values = [_T["diagnostic_msgs/msg/KeyValue"](key=CENTRED_KEY, value=str(centred).lower())]
            events.append((t, 3, "/scan/status", _T["diagnostic_msgs/msg/DiagnosticStatus"](
                level=level, name="clinician", message="centred" if centred else "guiding", hardware_id="",
                values=values)))
    metadata = BagMetadata(scenario_name=name, scenario_index=seed, scenario_json=json.dumps(scenario),
                           recorded_by="us_demonstrations.synthetic")
    with BagWriter(out_dir, name, topics=topics, metadata=metadata) as bag:
        for t, _, topic, msg in sorted(events, key=lambda e: (e[0], e[1])):
            if topic not in omit:
                bag.write_message(topic, msg, ns(t))
    return bag.path
