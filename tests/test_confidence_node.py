"""confidence_node through real topics (inside the private network namespace of scripts/test).

Starts the installed executable (found in the ament index like ``ros2 run``) on its own
ROS_DOMAIN_ID, publishes synthetic B-mode frames on /us/image and checks /us/confidence (32FC1,
header copied, equal to the exact map) and /us/confidence_moment (labelled layout, values); then
bad frames (wrong encoding, wrong step, empty, too few rows, NaN in a 32FC1 image) are dropped
with an error and the node still answers the next good frame. The message conversions are also
checked directly, without DDS.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

from us_perception import confidence_map, confidence_moment  # noqa: E402
from us_perception.confidence_node import MapperSettings, close_mapper, confidence_msg, image_from_msg  # noqa: E402
from us_perception.synthetic_bmode import StreamSpec, bmode_stream  # noqa: E402

WAIT_S = 60.0  # generous upper bound for discovery and the first frame on a loaded machine


def image_msg(image: np.ndarray, sec: int, encoding: str = "mono8", step: int | None = None) -> Image:
    """An Image message of a 2-D array (bytes as they are), stamped (sec, 123), frame 'probe'."""
    width = image.shape[1] if image.ndim == 2 else 0
    msg = Image(height=image.shape[0], width=width, encoding=encoding, is_bigendian=0,
                step=image.itemsize * width if step is None else step)
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = 123
    msg.header.frame_id = "probe"
    msg.data = image.tobytes()
    return msg


class TopicProbe:
    """Test-side node on its own context: publishes /us/image, records the confidence node's output."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("confidence_test_probe", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pub = self.node.create_publisher(Image, "/us/image", qos_profile_sensor_data)
        self.maps: dict[int, Image] = {}
        self.moments: list[Float32MultiArray] = []
        self.node.create_subscription(Image, "/us/confidence", lambda m: self.maps.__setitem__(m.header.stamp.sec, m),
                                      qos_profile_sensor_data)
        self.node.create_subscription(Float32MultiArray, "/us/confidence_moment", self.moments.append, 10)

    def spin_until(self, condition: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + WAIT_S
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"gave up waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def send_until_answered(self, msg: Image) -> Image:
        """Publish (best effort) until the map with this stamp comes back; return it."""
        sec = msg.header.stamp.sec
        deadline = time.monotonic() + WAIT_S
        while sec not in self.maps:
            if time.monotonic() > deadline:
                raise AssertionError(f"no /us/confidence for the frame stamped {sec}")
            self.pub.publish(msg)
            end = time.monotonic() + 1.0
            while sec not in self.maps and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.05)
        return self.maps[sec]

    def send_a_few_times(self, msg: Image) -> None:
        for _ in range(3):
            self.pub.publish(msg)
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def map_of(msg: Image) -> np.ndarray:
    return image_from_msg(msg).astype(np.float64)


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return list(bmode_stream(3, StreamSpec(height=96, width=80, seed=9)))


def test_image_conversion_accepts_mono8_and_32fc1_and_rejects_bad_frames(frames: list[np.ndarray]) -> None:
    frame = frames[0]
    assert np.array_equal(image_from_msg(image_msg(frame, 1)), frame)
    padded = np.zeros((frame.shape[0], frame.shape[1] + 3), np.uint8)
    padded[:, : frame.shape[1]] = frame
    msg = image_msg(padded, 1)
    msg.width = frame.shape[1]
    assert np.array_equal(image_from_msg(msg), frame)  # row padding (step > width) is allowed
    floats = frame.astype(np.float32) / 255.0
    assert np.array_equal(image_from_msg(image_msg(floats, 1, encoding="32FC1")), floats)
    big = image_msg(floats.astype(">f4"), 1, encoding="32FC1")
    big.is_bigendian = 1
    assert np.array_equal(image_from_msg(big), floats)
    nan = floats.copy()
    nan[5, 5] = np.nan
    bad = [image_msg(frame, 1, encoding="rgb8"), image_msg(frame, 1, step=10), image_msg(np.zeros((0, 0), np.uint8), 1),
           image_msg(nan, 1, encoding="32FC1"), image_msg(frame[:, :-1].copy(), 1, step=frame.shape[1])]
    for msg in bad:
        with pytest.raises(ValueError):
            image_from_msg(msg)
    conf = np.linspace(0, 1, 12).reshape(3, 4)
    out = confidence_msg(conf, image_msg(frame, 7).header)
    assert (out.encoding, out.step, out.header.stamp.sec) == ("32FC1", 16, 7)
    assert np.allclose(image_from_msg(out), conf, atol=1e-7)


def test_settings_build_the_requested_mode_and_reject_bad_ones(frames: list[np.ndarray]) -> None:
    exact = MapperSettings(2.0, 90.0, 0.05, "exact", 1).build()
    fast = MapperSettings(2.0, 90.0, 0.05, "fast", 1).build()
    assert np.abs(exact(frames[0]) - fast(frames[0])).max() <= 1e-10
    threaded = MapperSettings(2.0, 90.0, 0.05, "fast", 1, threads=2).build()
    assert np.abs(threaded(frames[0]) - exact(frames[0])).max() <= 1e-10
    pooled = MapperSettings(2.0, 90.0, 0.05, "fast", 1, solver="cholmod", workers=2).build()
    try:
        assert np.abs(pooled(frames[0]) - exact(frames[0])).max() <= 1e-10
    finally:
        close_mapper(pooled)
    with pytest.raises(RuntimeError, match="closed"):
        pooled(frames[0])
    for bad in (MapperSettings(2.0, 90.0, 0.05, "quick", 1), MapperSettings(2.0, 0.0, 0.05, "exact", 1),
                MapperSettings(2.0, 90.0, 0.05, "fast", 0), MapperSettings(2.0, 90.0, 0.05, "fast", 1, solver="lu"),
                MapperSettings(2.0, 90.0, 0.05, "fast", 1, threads=4)):
        with pytest.raises(ValueError):
            bad.build()


@pytest.mark.ros
def test_node_answers_and_survives_bad_frames(tmp_path, frames: list[np.ndarray], monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))  # private to this test process
    spec = NodeSpec("us_perception", "confidence_node", params_files=["config/confidence.yaml"])
    with Graph([spec], tmp_path) as graph:
        probe = TopicProbe()
        try:
            probe.spin_until(lambda: probe.pub.get_subscription_count() > 0, "the node's /us/image subscription")
            answer = probe.send_until_answered(image_msg(frames[0], sec=11))
            assert (answer.height, answer.width, answer.encoding, answer.step) == (96, 80, "32FC1", 320)
            assert answer.header.frame_id == "probe" and answer.header.stamp.nanosec == 123
            expected = confidence_map(frames[0])
            assert np.abs(map_of(answer) - expected).max() <= 1e-6
            probe.spin_until(lambda: len(probe.moments) > 0, "a confidence moment")
            moment = probe.moments[-1]
            assert [d.label for d in moment.layout.dim] == ["moment,moment_normalised,mean_confidence"]
            assert moment.layout.dim[0].size == 3
            np.testing.assert_allclose(moment.data, confidence_moment(expected).as_array(), rtol=1e-5)

            rgb = np.zeros((96, 240), np.uint8)
            nan = frames[1].astype(np.float32)
            nan[40, 40] = np.nan
            bad = [image_msg(rgb, sec=20, encoding="rgb8"), image_msg(frames[1], sec=21, step=50),
                   image_msg(np.zeros((0, 0), np.uint8), sec=22), image_msg(frames[1][:2], sec=23),
                   image_msg(nan, sec=24, encoding="32FC1")]
            for msg in bad:
                probe.send_a_few_times(msg)
            floats = frames[2].astype(np.float32) / 255.0
            answer = probe.send_until_answered(image_msg(floats, sec=31, encoding="32FC1"))
            assert np.abs(map_of(answer) - confidence_map(floats)).max() <= 1e-6
            probe.send_until_answered(image_msg(frames[1], sec=32))
            graph.check()  # still alive
            assert not {20, 21, 22, 23, 24} & set(probe.maps)
            assert all(np.all(np.isfinite(m.data)) for m in probe.moments)
        finally:
            probe.close()
    log = (tmp_path / "confidence_node.log").read_text()
    assert "dropped a bad /us/image frame" in log and "encoding 'rgb8'" in log


@pytest.mark.ros
def test_node_with_two_worker_processes_publishes_exact_maps_in_stamp_order(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(20 + (os.getpid() + 40) % 80))
    stream = list(bmode_stream(12, StreamSpec(height=96, width=80, seed=10)))
    spec = NodeSpec("us_perception", "confidence_node", params_files=["config/confidence.yaml"],
                    parameters={"workers": 2})
    with Graph([spec], tmp_path) as graph:
        probe = TopicProbe()
        order: list[int] = []
        probe.node.create_subscription(Image, "/us/confidence", lambda m: order.append(m.header.stamp.sec),
                                       qos_profile_sensor_data)
        try:
            probe.spin_until(lambda: probe.pub.get_subscription_count() > 0, "the node's /us/image subscription")
            probe.send_until_answered(image_msg(stream[0], sec=100))  # the workers are up
            for k, frame in enumerate(stream[1:], start=101):  # a burst: frames overlap in the two workers
                probe.pub.publish(image_msg(frame, sec=k))
                probe.executor.spin_once(timeout_sec=0.01)
            probe.spin_until(lambda: 100 + len(stream) - 1 in probe.maps, "the map of the last frame of the burst")
            graph.check()
        finally:
            probe.close()
    assert order == sorted(order)  # never published backwards
    for sec, msg in probe.maps.items():
        assert np.abs(map_of(msg) - confidence_map(stream[sec - 100])).max() <= 1e-6
    assert "workers" in (tmp_path / "confidence_node.log").read_text()
