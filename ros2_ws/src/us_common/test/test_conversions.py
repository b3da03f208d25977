"""Message conversions (no DDS: messages only)."""
import numpy as np
import pytest

pytest.importorskip("rclpy")
from geometry_msgs.msg import Pose as PoseMsg  # noqa: E402
from geometry_msgs.msg import Wrench  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from us_common.geometry import Pose  # noqa: E402
from us_common.ros.conversions import (fill_pose, fill_wrench, image_from_msg, image_msg, labelled_array,  # noqa: E402
                                       ns_to_s, pose_from_msg, set_stamp, stamp_key, wrench_to_array)


def test_images_round_trip_and_bad_ones_are_refused():
    gray = np.arange(12, dtype=np.uint8).reshape(3, 4)
    msg = image_msg(gray)
    assert (msg.encoding, msg.step) == ("mono8", 4)
    np.testing.assert_array_equal(image_from_msg(msg), gray)
    mask = image_msg(gray > 5)
    assert set(np.unique(image_from_msg(mask))) == {0, 255}
    floats = image_msg(np.linspace(0, 1, 12).reshape(3, 4))
    assert (floats.encoding, floats.step, floats.is_bigendian) == ("32FC1", 16, 0)
    assert image_from_msg(floats).dtype == np.float32
    with pytest.raises(ValueError, match="not supported"):
        image_from_msg(floats, encodings=("mono8",))
    with pytest.raises(ValueError, match="empty"):
        image_from_msg(Image(encoding="mono8"))
    with pytest.raises(ValueError):
        image_msg(np.zeros((2, 2), np.int32))


def test_labelled_array_stamps_poses_and_wrenches():
    arr = labelled_array(("a", "b"), [1.0, 2.0])
    assert [d.label for d in arr.layout.dim] == ["a,b"] and arr.layout.dim[0].size == 2
    with pytest.raises(ValueError):
        labelled_array(("a",), [1.0, 2.0])
    msg = Image()
    set_stamp(msg.header, 3_000_000_005)
    assert stamp_key(msg.header) == (3, 5)
    pose = Pose(np.array([0.1, 0.2, 0.3]), np.diag([1.0, -1.0, -1.0]))
    back = pose_from_msg(fill_pose(PoseMsg(), pose))
    np.testing.assert_allclose(back.position, pose.position)
    np.testing.assert_allclose(back.rotation, pose.rotation, atol=1e-12)
    w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    np.testing.assert_array_equal(wrench_to_array(fill_wrench(Wrench(), w)), w)


def test_seconds_from_nanoseconds_round_the_same_at_every_whole_second_of_one_binade():
    base, grid = 2 ** 20, 1024  # the scan graph's placements: 2^20 s + k x 1024 s
    offsets = np.random.default_rng(3).integers(0, 65 * 10 ** 9, 300)
    first = [ns_to_s(base * 10 ** 9 + int(t)) - base for t in offsets]
    for k in (1, 7, 1023):
        start = (base + k * grid) * 10 ** 9
        assert [ns_to_s(start + int(t)) - (base + k * grid) for t in offsets] == first  # to the bit
    # what a stamp's sec + nanosec * 1e-9 gives, and close to ns * 1e-9
    msg = Image()
    set_stamp(msg.header, base * 10 ** 9 + 123_456_789)
    assert ns_to_s(base * 10 ** 9 + 123_456_789) == msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    assert ns_to_s(base * 10 ** 9 + 123_456_789) == pytest.approx(base + 0.123456789, abs=1e-9)
    # the plain product is not translation-exact: it rounds differently at another whole second
    plain = [[((base + k * grid) * 10 ** 9 + int(t)) * 1e-9 - (base + k * grid) for t in offsets] for k in range(64)]
    assert any(p != plain[0] for p in plain[1:])
