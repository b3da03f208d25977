"""``usscan echo TOPIC``: print each message of a topic on one line (like ``ros2 topic echo``).

Waits up to ``--wait`` seconds for a publisher, takes the message type from the graph and a QoS
that matches the publishers (latched topics deliver their last message), then prints
`message_line.message_line` for each message until ``--once`` / ``-n N`` or Ctrl-C.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from .message_line import SHOWN_ITEMS, message_line
from .ros_probe import matching_qos, message_class, observer, publishers, spin_for


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("topic", help="topic name, e.g. /us/features")
    parser.add_argument("--graph", help="the running graph to join (default: the current private namespace, "
                                        "else the only running graph)")
    count = parser.add_mutually_exclusive_group()
    count.add_argument("--once", action="store_true", help="print one message and exit")
    count.add_argument("-n", dest="count", type=int, default=0,
                       help="exit after N messages (default: run until Ctrl-C)")
    parser.add_argument("--wait", type=float, default=10.0, help="seconds to wait for a publisher (default 10)")
    parser.add_argument("--items", type=int, default=SHOWN_ITEMS,
                        help=f"array items printed before '... (N values)' (default {SHOWN_ITEMS})")


def run(args: argparse.Namespace) -> int:
    """Run ``usscan echo``: print each message of ``args.topic`` on one line.

    Args:
        args: the parsed options (``topic``, ``--once`` / ``-n``, ``--wait`` s, ``--items``).

    Returns:
        0.

    Raises:
        ValueError: bad options, no publisher within ``--wait`` or a topic of several types.
    """
    count = 1 if args.once else args.count
    if count < 0:
        raise ValueError(f"-n must be >= 0, got {count}")
    if args.items < 1:
        raise ValueError(f"--items must be >= 1, got {args.items}")
    topic = args.topic if args.topic.startswith("/") else "/" + args.topic
    with observer("usscan_echo") as (node, executor):
        deadline = time.monotonic() + args.wait
        while not (infos := publishers(node, topic)):
            if time.monotonic() > deadline:
                raise ValueError(f"no publisher of {topic} within {args.wait:g} s")
            spin_for(executor, 0.1)
        types = sorted({info.topic_type for info in infos})
        if len(types) != 1:
            raise ValueError(f"{topic} is published with several types: {', '.join(types)}")
        printed = 0

        def show(msg: object) -> None:
            nonlocal printed
            print(message_line(msg, args.items), flush=True)
            printed += 1

        node.create_subscription(message_class(types[0]), topic, show, matching_qos(infos))
        try:
            while count == 0 or printed < count:
                executor.spin_once(timeout_sec=0.1)
        except BrokenPipeError:  # the reader went away (e.g. `| head`): stop quietly
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
