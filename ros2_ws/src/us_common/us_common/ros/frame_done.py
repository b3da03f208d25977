"""``/sim/frame_done``: how a node tells the sim's lockstep that it is done with an image.

std_msgs/Header: ``stamp`` = the image's stamp, ``frame_id`` = the node's name (reliable, depth
10). The sim (``lockstep.enabled``) waits after each image until each of its frame consumers has
sent one for that image's stamp (`us_sim_bridge.lockstep`); a node sends it only with its own
``lockstep`` parameter on, after it has published everything it makes of the image.
"""
from __future__ import annotations

from builtin_interfaces.msg import Time
from rclpy.node import Node
from std_msgs.msg import Header

from ..parameters import ParameterSpec
from . import qos

TOPIC = "/sim/frame_done"
QOS = qos.RELIABLE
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
