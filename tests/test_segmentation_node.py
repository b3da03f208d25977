"""segmentation_node through real topics (inside the private network namespace of scripts/test).

Starts the installed executable (found in the ament index like ``ros2 run``), publishes rendered
frames on /us/image and checks /us/mask, /us/features and /us/seroma: stamps and header copied,
mask shape and values, the labelled feature layout, features that match the mask, a seroma point
only for visible frames; then bad frames (wrong encoding, wrong step, empty) are dropped with an
error and the node still answers the next good frame.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PointStamped  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402
from us_common.parameters import parameter_file_mismatches, read_parameter_file  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.testing import WAIT_S, TopicProbe, wait_for  # noqa: E402
from us_sim_bridge.image_plane import ImagePlane  # noqa: E402
from us_sim_bridge.scenario import generate_scenarios  # noqa: E402
from us_sim_bridge.ultrasound_renderer import render  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

from us_perception.features import mask_features  # noqa: E402
from us_perception.segmentation_node import SPECS  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "us_perception" / "config" / "segmentation.yaml"


def _image_msg(image: np.ndarray, sec: int, encoding: str = "mono8", step: int | None = None) -> Image:
    msg = Image(height=image.shape[0], width=image.shape[1] if image.ndim == 2 else 0, encoding=encoding,
                is_bigendian=0, step=image.shape[1] if step is None else step)
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = 123
    msg.header.frame_id = "probe"
    msg.data = image.tobytes()
    return msg


class SegmentationProbe(TopicProbe):
    """Publishes images, records everything the segmentation node sends (masks and seroma by stamp second)."""

    def __init__(self) -> None:
        super().__init__("segmentation_test_probe")
        self.pub = self.publisher(Image, "/us/image", qos.SENSOR)
        self.record(Image, "/us/mask", qos.SENSOR, key="masks")
        self.record(Float32MultiArray, "/us/features", qos.RELIABLE, key="features")
        self.record(PointStamped, "/us/seroma", qos.RELIABLE, key="seroma")

    @property
    def masks(self) -> dict[int, Image]:
        return {m.header.stamp.sec: m for m in self.messages("masks")}

    @property
    def feature_order(self) -> list[Float32MultiArray]:
        return self.messages("features")

    @property
    def seroma(self) -> dict[int, PointStamped]:
        return {m.header.stamp.sec: m for m in self.messages("seroma")}

    def send_until_answered(self, msg: Image) -> None:
        """Publish (best effort) until the mask with this stamp comes back."""
        sec = msg.header.stamp.sec

        def answered() -> bool:
            self.pub.publish(msg)
            try:  # give this copy half a second before sending another
                return self.wait_for(lambda: sec in self.masks, f"the mask stamped {sec}", timeout_s=0.5)
            except AssertionError:
                return False

        wait_for(answered, f"/us/mask for the frame stamped {sec}", WAIT_S)


@pytest.fixture(scope="module")
def frames():
    """A frame showing the seroma (centred pose, pressed in) and its ground-truth mask."""
    scenario = generate_scenarios(1, seed=4242)[0]
    phantom = scenario.phantom()
    polar, azimuth = phantom.centred_probe_angles()
    image, mask = render(phantom, phantom.probe_pose(polar, azimuth, 0.4, 0.003), np.random.default_rng(1),
                         tissue_seed=77)
    assert mask.sum() > 2000
    return image, mask


def test_config_matches_the_specs():
    assert parameter_file_mismatches(read_parameter_file(CONFIG), SPECS) == []


def test_node_answers_and_survives_bad_frames(tmp_path, frames):
    image, truth = frames
    spec = NodeSpec("us_perception", "segmentation_node", params_files=["config/segmentation.yaml"])
    with Graph([spec], tmp_path) as graph:
        probe = SegmentationProbe()
        try:
            probe.wait_for(lambda: probe.pub.get_subscription_count() > 0, "the node's /us/image subscription")
            probe.send_until_answered(_image_msg(image, sec=11))
            probe.wait_for(lambda: any(f.data[3] == 1.0 for f in probe.feature_order) and 11 in probe.seroma,
                             "features and seroma of frame 11")
            mask_msg = probe.masks[11]
            assert (mask_msg.height, mask_msg.width, mask_msg.encoding, mask_msg.step) == (256, 256, "mono8", 256)
            assert mask_msg.header.frame_id == "probe" and mask_msg.header.stamp.nanosec == 123
            mask = np.frombuffer(bytes(mask_msg.data), np.uint8).reshape(256, 256)
            assert set(np.unique(mask)) <= {0, 255}
            pred = mask > 0
            dice = 2 * np.logical_and(pred, truth).sum() / (pred.sum() + truth.sum())
            assert dice > 0.9

            feats = [f for f in probe.feature_order if f.data[3] == 1.0][0]
            assert [d.label for d in feats.layout.dim] == ["area_m2,centroid_lateral_m,centroid_depth_m,visible",
                                                         "image_stamp_ns=11000000123"]  # the image they come from
            assert feats.layout.dim[0].size == 4
            plane = ImagePlane()
            expected = mask_features(pred, plane.pixel_spacing_m)
            np.testing.assert_allclose(
                feats.data, [expected.area_m2, expected.centroid_lateral_m, expected.centroid_depth_m, 1.0],
                rtol=1e-5, atol=1e-7)
            point = probe.seroma[11]
            assert point.header.frame_id == "probe"
            assert (point.header.stamp.sec, point.header.stamp.nanosec) == (11, 123)
            assert (point.point.x, point.point.y, point.point.z) == pytest.approx(
                (feats.data[1], 0.0, feats.data[2]), abs=1e-6)

            # bad frames: dropped with an error, the node keeps going
            rgb = np.zeros((256, 256, 3), np.uint8)
            bad_encoding = _image_msg(rgb.reshape(256, 768), sec=20, encoding="rgb8", step=768)
            bad_step = _image_msg(image, sec=21, step=200)
            empty = _image_msg(np.zeros((0, 0), np.uint8), sec=22)
            for msg in (bad_encoding, bad_step, empty):
                for _ in range(3):
                    probe.pub.publish(msg)
                    probe.spin_once(0.05)
            # a seroma-free frame: features say not visible, no /us/seroma for it
            blank = np.full((256, 256), 90, np.uint8)
            probe.send_until_answered(_image_msg(blank, sec=30))
            probe.send_until_answered(_image_msg(image, sec=31))
            probe.wait_for(lambda: 31 in probe.seroma, "the seroma of frame 31")
            graph.check()  # still alive
            assert not {20, 21, 22} & set(probe.masks)
            assert 30 not in probe.seroma
            assert any(f.data[3] == 0.0 for f in probe.feature_order)  # the blank frame: not visible
            assert all(np.all(np.isfinite(f.data)) for f in probe.feature_order)
        finally:
            probe.close()
    log = (tmp_path / "segmentation_node.log").read_text()
    assert "dropped a bad /us/image frame" in log and "encoding 'rgb8'" in log
