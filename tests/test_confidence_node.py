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
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402
from us_common.parameters import parameter_file_mismatches, read_parameter_file  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.conversions import image_from_msg, image_msg  # noqa: E402
from us_common.ros.testing import WAIT_S, TopicProbe, wait_for  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

from us_perception import confidence_map, confidence_moment  # noqa: E402
from us_perception.confidence.stream import MapperSettings, close_mapper  # noqa: E402
from us_perception.confidence_node import NODE_SPECS  # noqa: E402
from us_perception.synthetic_bmode import StreamSpec, bmode_stream  # noqa: E402


CONFIG = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "us_perception" / "config" / "confidence.yaml"


def frame_msg(image: np.ndarray, sec: int, encoding: str = "mono8", step: int | None = None) -> Image:
    """An Image message of a 2-D array (bytes as they are), stamped (sec, 123), frame 'probe'."""
    width = image.shape[1] if image.ndim == 2 else 0
    msg = Image(height=image.shape[0], width=width, encoding=encoding, is_bigendian=0,
                step=image.itemsize * width if step is None else step)
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = 123
    msg.header.frame_id = "probe"
    msg.data = image.tobytes()
    return msg


class ConfidenceProbe(TopicProbe):
    """Publishes /us/image, records the confidence node's output (maps by stamp second)."""

    def __init__(self) -> None:
        super().__init__("confidence_test_probe")
        self.pub = self.publisher(Image, "/us/image", qos.SENSOR)
        self.record(Image, "/us/confidence", qos.SENSOR, key="maps")
        self.record(Float32MultiArray, "/us/confidence_moment", qos.RELIABLE, key="moments")

    @property
    def maps(self) -> dict[int, Image]:
        return {m.header.stamp.sec: m for m in self.messages("maps")}

    @property
    def moments(self) -> list[Float32MultiArray]:
        return self.messages("moments")

    def send_until_answered(self, msg: Image) -> Image:
        """Publish (best effort) until the map with this stamp comes back; return it."""
        sec = msg.header.stamp.sec

        def answered() -> Image | None:
            self.pub.publish(msg)
            try:  # give this copy a second before sending another
                return self.wait_for(lambda: self.maps.get(sec), f"the map stamped {sec}", timeout_s=1.0)
            except AssertionError:
                return None

        return wait_for(answered, f"/us/confidence for the frame stamped {sec}", WAIT_S)

    def send_a_few_times(self, msg: Image) -> None:
        for _ in range(3):
            self.pub.publish(msg)
            self.spin_once(0.05)


def map_of(msg: Image) -> np.ndarray:
    return image_from_msg(msg).astype(np.float64)


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return list(bmode_stream(3, StreamSpec(height=96, width=80, seed=9)))


def test_image_conversion_accepts_mono8_and_32fc1_and_rejects_bad_frames(frames: list[np.ndarray]) -> None:
    frame = frames[0]
    assert np.array_equal(image_from_msg(frame_msg(frame, 1)), frame)
    padded = np.zeros((frame.shape[0], frame.shape[1] + 3), np.uint8)
    padded[:, : frame.shape[1]] = frame
    msg = frame_msg(padded, 1)
    msg.width = frame.shape[1]
    assert np.array_equal(image_from_msg(msg), frame)  # row padding (step > width) is allowed
    floats = frame.astype(np.float32) / 255.0
    assert np.array_equal(image_from_msg(frame_msg(floats, 1, encoding="32FC1")), floats)
    big = frame_msg(floats.astype(">f4"), 1, encoding="32FC1")
    big.is_bigendian = 1
    assert np.array_equal(image_from_msg(big), floats)
    nan = floats.copy()
    nan[5, 5] = np.nan
    bad = [frame_msg(frame, 1, encoding="rgb8"), frame_msg(frame, 1, step=10), frame_msg(np.zeros((0, 0), np.uint8), 1),
           frame_msg(nan, 1, encoding="32FC1"), frame_msg(frame[:, :-1].copy(), 1, step=frame.shape[1])]
    for msg in bad:
        with pytest.raises(ValueError):
            image_from_msg(msg)
    conf = np.linspace(0, 1, 12).reshape(3, 4)
    out = image_msg(conf, frame_msg(frame, 7).header)
    assert (out.encoding, out.step, out.header.stamp.sec) == ("32FC1", 16, 7)
    assert np.allclose(image_from_msg(out), conf, atol=1e-7)


def test_config_matches_the_specs() -> None:
    assert parameter_file_mismatches(read_parameter_file(CONFIG), NODE_SPECS) == []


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
        probe = ConfidenceProbe()
        try:
            probe.wait_for(lambda: probe.pub.get_subscription_count() > 0, "the node's /us/image subscription")
            lifted = frames[0].copy()
            lifted[:, :16] = 0  # the left fifth of the array off the skin
            answer = probe.send_until_answered(frame_msg(lifted, sec=11))
            assert (answer.height, answer.width, answer.encoding, answer.step) == (96, 80, "32FC1", 320)
            assert answer.header.frame_id == "probe" and answer.header.stamp.nanosec == 123
            expected = confidence_map(lifted)
            assert np.abs(map_of(answer) - expected).max() <= 1e-6
            probe.wait_for(lambda: len(probe.moments) > 0, "a confidence moment")
            moment = probe.moments[-1]
            assert [d.label for d in moment.layout.dim] == [
                "moment,moment_normalised,mean_confidence,uncoupled_left,uncoupled_right",
                "image_stamp_ns=11000000123"]  # the image it was made of (us_common.ros.conversions.image_stamp_ns)
            assert moment.layout.dim[0].size == 5
            np.testing.assert_allclose(moment.data[:3], confidence_moment(expected).as_array(), rtol=1e-5)
            np.testing.assert_allclose(moment.data[3:], [16 / 80, 0.0], atol=1e-6)

            rgb = np.zeros((96, 240), np.uint8)
            nan = frames[1].astype(np.float32)
            nan[40, 40] = np.nan
            bad = [frame_msg(rgb, sec=20, encoding="rgb8"), frame_msg(frames[1], sec=21, step=50),
                   frame_msg(np.zeros((0, 0), np.uint8), sec=22), frame_msg(frames[1][:2], sec=23),
                   frame_msg(nan, sec=24, encoding="32FC1")]
            for msg in bad:
                probe.send_a_few_times(msg)
            floats = frames[2].astype(np.float32) / 255.0
            answer = probe.send_until_answered(frame_msg(floats, sec=31, encoding="32FC1"))
            assert np.abs(map_of(answer) - confidence_map(floats)).max() <= 1e-6
            probe.send_until_answered(frame_msg(frames[1], sec=32))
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
        probe = ConfidenceProbe()
        order: list[int] = []
        probe.node.create_subscription(Image, "/us/confidence", lambda m: order.append(m.header.stamp.sec), qos.SENSOR)
        try:
            probe.wait_for(lambda: probe.pub.get_subscription_count() > 0, "the node's /us/image subscription")
            probe.send_until_answered(frame_msg(stream[0], sec=100))  # the workers are up
            for k, frame in enumerate(stream[1:], start=101):  # a burst: frames overlap in the two workers
                probe.pub.publish(frame_msg(frame, sec=k))
                probe.spin_once(0.01)
            probe.wait_for(lambda: 100 + len(stream) - 1 in probe.maps, "the map of the last frame of the burst")
            graph.check()
        finally:
            probe.close()
    assert order == sorted(order)  # never published backwards
    for sec, msg in probe.maps.items():
        assert np.abs(map_of(msg) - confidence_map(stream[sec - 100])).max() <= 1e-6
    assert "workers" in (tmp_path / "confidence_node.log").read_text()


@pytest.mark.ros
def test_node_capped_at_10_hz_maps_every_third_frame_of_30_and_reports_each_done(tmp_path, frames, monkeypatch) -> None:
    from std_msgs.msg import Header

    from us_common.ros import frame_done

    monkeypatch.setenv("ROS_DOMAIN_ID", str(20 + (os.getpid() + 20) % 80))
    spec = NodeSpec("us_perception", "confidence_node", params_files=["config/confidence.yaml"],
                    parameters={"max_rate_hz": 10.0, "lockstep": True})
    with Graph([spec], tmp_path) as graph:
        probe = ConfidenceProbe()
        probe.record(Header, frame_done.TOPIC, frame_done.QOS, key="done")
        stamp_ns = [50_000_000_000 + round(k * 1e9 / 30) for k in range(9)]
        try:
            probe.wait_for(lambda: probe.pub.get_subscription_count() > 0, "the node's /us/image subscription")
            for k, ns in enumerate(stamp_ns):
                msg = frame_msg(frames[k % len(frames)], sec=ns // 1_000_000_000)
                msg.header.stamp.nanosec = ns % 1_000_000_000
                done = lambda: any(d.stamp.sec * 1_000_000_000 + d.stamp.nanosec == ns  # noqa: E731
                                   for d in probe.messages("done"))

                def answered(msg=msg, done=done) -> bool:
                    probe.pub.publish(msg)
                    try:
                        return probe.wait_for(done, "its /sim/frame_done", timeout_s=1.0)
                    except AssertionError:
                        return False

                wait_for(answered, f"/sim/frame_done for frame {k}", WAIT_S)
            graph.check()
        finally:
            probe.close()
    mapped = sorted(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in probe.messages("maps"))
    assert mapped == stamp_ns[::3]
    assert all(d.frame_id == "confidence" for d in probe.messages("done"))
