"""usscan echo's one-line message format: dotted fields, short arrays, nested messages in lists."""
import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, String

from usscan.message_line import message_line


def test_nested_fields_are_dotted_and_strings_quoted():
    msg = PointStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 5, "probe"
    msg.point.x, msg.point.y = 0.25, -1e-7
    assert message_line(msg) == ("header.stamp.sec=12 header.stamp.nanosec=5 header.frame_id='probe' "
                                 "point.x=0.25 point.y=-1e-07 point.z=0")
    assert message_line(String(data="")) == "data=''"


def test_long_arrays_are_shortened_with_their_length():
    image = Image(height=256, width=256, encoding="mono8", step=256)
    image.data = np.arange(65536, dtype=np.uint8).tobytes()
    assert message_line(image).endswith("step=256 data=[0, 1, 2, 3, ... (65536 values)]")
    array = Float32MultiArray(data=[0.5, 1.5])
    array.layout.dim = [MultiArrayDimension(label="xy", size=2, stride=2)]
    assert message_line(array, shown=1) == ("layout.dim=[{label='xy' size=2 stride=2}] layout.data_offset=0 "
                                            "data=[0.5, ... (2 values)]")
    info = CameraInfo()
    assert "k=[0, 0, 0, 0, ... (9 values)]" in message_line(info)  # fixed-size (numpy) arrays too


def test_bad_input():
    with pytest.raises(TypeError, match="not a ROS message"):
        message_line({"data": 1})
    with pytest.raises(ValueError, match="shown"):
        message_line(String(), shown=0)
