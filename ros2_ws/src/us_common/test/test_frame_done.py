"""The lockstep's stamped joint velocity command: the state stamp survives the round trip, others have none."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from us_common.ros.frame_done import command_stamp_ns, stamped_command  # noqa: E402


def test_a_stamped_command_names_its_state_and_keeps_its_values():
    msg = stamped_command([0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 1.5], 61_234_000_000)
    assert command_stamp_ns(msg) == 61_234_000_000
    assert list(msg.data) == [0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 1.5]
    assert msg.layout.dim[0].size == 7


@pytest.mark.parametrize("label", ["", "panda_joints", "state_stamp_ns=", "state_stamp_ns=12x"])
def test_other_commands_have_no_stamp(label):
    msg = Float64MultiArray(data=[0.0] * 7)
    if label:
        msg.layout.dim = [MultiArrayDimension(label=label, size=7, stride=7)]
    assert command_stamp_ns(msg) is None
