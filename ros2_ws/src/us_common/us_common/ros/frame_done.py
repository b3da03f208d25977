"""The lockstep's messages: ``/sim/frame_done`` (a node is done with an image) and stamped commands.

std_msgs/Header: ``stamp`` = the image's stamp, ``frame_id`` = the node's name (reliable, depth
10). The sim (``lockstep.enabled``) waits after each image until each of its frame consumers has
sent one for that image's stamp (`us_sim_bridge.lockstep`); a node sends it only with its own
``lockstep`` parameter on, after it has published everything it makes of the image.

A lockstep controller names the state sample each joint velocity command answers in the
command's layout (std_msgs/Float64MultiArray ``layout.dim[0].label`` = ``COMMAND_STAMP_LABEL`` +
the stamp in ns; ros2_control's forward controllers ignore the layout), so the sim applies each
command at its turn (`us_sim_bridge.lockstep`).
"""
from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Time
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension

from ..parameters import ParameterSpec
from . import qos

TOPIC = "/sim/frame_done"
QOS = qos.RELIABLE
COMMAND_STAMP_LABEL = "state_stamp_ns="
#: the ``lockstep`` parameter of a node that only reports being done (perception)
LOCKSTEP_SPEC = ParameterSpec("lockstep", False, "after each /us/image, publish /sim/frame_done with its stamp once "
                              "everything made of it is published (the sim's lockstep waits for it)")


class FrameDone:
    """Publishes ``/sim/frame_done`` for one node (nothing when ``enabled`` is False).

    Args:
        node: the publishing node; its name goes in ``frame_id``.
        enabled: the node's ``lockstep`` parameter.
    """

    def __init__(self, node: Node, enabled: bool) -> None:
        self._name = node.get_name()
        self._pub = node.create_publisher(Header, TOPIC, QOS) if enabled else None

    @property
    def enabled(self) -> bool:
        """True when the node takes part in the lockstep."""
        return self._pub is not None

    def publish(self, stamp: Time) -> None:
        """Done with the image of ``stamp``."""
        if self._pub is not None:
            self._pub.publish(Header(stamp=stamp, frame_id=self._name))


def stamped_command(joint_velocities: Sequence[float], state_ns: int) -> Float64MultiArray:
    """A joint velocity command that names the state sample (stamp, ns) it answers."""
    values = [float(v) for v in joint_velocities]
    dim = MultiArrayDimension(label=f"{COMMAND_STAMP_LABEL}{int(state_ns)}", size=len(values), stride=len(values))
    msg = Float64MultiArray(data=values)
    msg.layout.dim = [dim]
    return msg


def command_stamp_ns(msg: Float64MultiArray) -> int | None:
    """The state stamp (ns) a command answers (`stamped_command`), or None for an unstamped one."""
    dims = msg.layout.dim
    label = dims[0].label if dims else ""
    if not label.startswith(COMMAND_STAMP_LABEL):
        return None
    try:
        return int(label[len(COMMAND_STAMP_LABEL):])
    except ValueError:
        return None
