"""usscan.scan.wall_latency: the image stamp read from serialized bytes, the pairing of decisions with
their image and target, and the probe on a live publisher (inside the private namespace)."""
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from us_common.ros import qos  # noqa: E402
from us_common.ros.conversions import set_stamp  # noqa: E402
from usscan.scan.graph import NAVIGATOR  # noqa: E402
from usscan.scan.wall_latency import Observed, WallLatencyProbe, image_stamp_ns, latencies_s  # noqa: E402


def test_the_image_stamp_is_read_from_the_serialized_header():
    msg = Image(height=2, width=3, encoding="mono8", step=3, data=bytes(6))
    set_stamp(msg.header, 12_345_678_901)
    assert image_stamp_ns(serialize_message(msg)) == 12_345_678_901
    with pytest.raises(ValueError, match="too short"):
        image_stamp_ns(b"\x00\x01\x00")


def test_each_decision_pairs_its_image_with_the_last_target_before_its_status():
    observed = Observed(images={100: 1_000, 200: 2_000},
                        targets=[1_500, 1_020, 2_040, 2_900],  # out of order: sorted by the pairing
                        decisions=[(1_030, 100), (2_050, 200), (3_000, 300), (2_010, 200)])
    # image 300 was never seen; the last decision's only earlier target predates its image
    assert np.allclose(latencies_s(observed), [20e-9, 40e-9])


@pytest.mark.ros
def test_the_probe_measures_the_wall_time_from_an_image_to_its_target():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("fake_graph", context=ctx)
    images = node.create_publisher(Image, "/us/image", qos.SENSOR)
    targets = node.create_publisher(PoseStamped, "/scan/target_pose", qos.RELIABLE)
    status = node.create_publisher(DiagnosticStatus, "/scan/status", qos.RELIABLE)
    try:
        with WallLatencyProbe() as probe:
            deadline = time.monotonic() + 10.0
            while min(images.get_subscription_count(), targets.get_subscription_count(),
                      status.get_subscription_count()) < 1:
                assert time.monotonic() < deadline, "the probe was not discovered"
                time.sleep(0.05)
            while not probe._observed.images:  # the probe's side matched too
                assert time.monotonic() < deadline, "the probe saw no image"
                images.publish(Image(height=1, width=1, encoding="mono8", step=1, data=b"\x00"))
                time.sleep(0.05)
            probe.take()
            for k in range(1, 6):
                image = Image(height=1, width=1, encoding="mono8", step=1, data=b"\x00")
                set_stamp(image.header, k * 33_000_000)
                images.publish(image)
                time.sleep(0.02)  # the "navigator" takes 20 ms
                targets.publish(PoseStamped())
                status.publish(DiagnosticStatus(name=NAVIGATOR, values=[
                    KeyValue(key="state", value="scanning"), KeyValue(key="image_stamp_s", value=f"{k * 0.033:.9f}")]))
                time.sleep(0.02)
            deadline = time.monotonic() + 5.0
            while len(probe._observed.decisions) < 5 and time.monotonic() < deadline:
                time.sleep(0.05)
            seen = latencies_s(probe.take())
        assert seen.size == 5
        assert np.all(seen >= 0.02) and np.all(seen < 0.2)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
