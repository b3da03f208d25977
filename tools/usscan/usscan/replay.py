"""``usscan replay BAG [--rate R | --fast]``: publish a bag's messages back on their topics, with the bag's time.

Like ``ros2 bag play --clock``: the messages (serialized CDR, passed through untouched) go out in
log-time order on their topics, each with the QoS its publisher offered (stored in the bag; a
latched topic stays latched), and ``/clock`` carries the bag's log time before each message, so
nodes with ``use_sim_time`` (the navigator) run on the recorded time. ``--rate R`` paces at R x
the recorded speed; ``--fast`` does not wait.

``--lockstep TRIGGER:REPLY[,REPLY...]`` paces on the subscribers instead: after each message on
TRIGGER it waits for one new message on every REPLY topic before going on (``--reply-timeout``),
so a node that keeps only its newest input (the perception nodes) sees every frame. Example:
replay the images of a bag through live perception and watch it reproduce /us/features::

    usscan replay BAG --fast --topics /us/image --lockstep /us/image:/us/features

``--topics`` / ``--exclude`` choose what is published (leave out the topics the live nodes
publish themselves). It runs in the network namespace of the graph it feeds (as ``topics`` /
``echo``: ``--graph NAME``, else the current private namespace, else the only running graph).
Exit code 1 when a lockstep reply did not come.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from .ros_probe import message_class, observer, spin_for

DISCOVERY_S = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("bag", type=Path, help="a bag directory (metadata.yaml + .mcap) or a bare .mcap file")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0, help="play at this multiple of the recorded speed (default 1)")
    pace.add_argument("--fast", action="store_true", help="do not wait between messages")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="publish only these topics")
    parser.add_argument("--exclude", nargs="+", metavar="TOPIC", default=[], help="do not publish these topics")
    parser.add_argument("--lockstep", metavar="TRIGGER:REPLY[,REPLY]",
                        help="after each TRIGGER message wait for one message on each REPLY topic")
    parser.add_argument("--reply-timeout", type=float, default=10.0,
                        help="seconds to wait for a lockstep reply before going on (default 10)")
    parser.add_argument("--wait", type=float, default=10.0,
                        help="seconds to wait for subscribers (and lockstep publishers) before starting "
                             "(default 10; stops early once every topic has one)")
    parser.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    parser.add_argument("--graph", help="the running graph to feed (default: the current private namespace, "
                                        "else the only running graph)")


def qos_profile(offered: list[Any]) -> Any:
    """The rclpy QoSProfile of a bag connection's first offered profile (reliable, depth 10 if none)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not offered:
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    q = offered[0]
    return QoSProfile(depth=max(1, int(q.depth)), history=HistoryPolicy(int(q.history.value)),
                      reliability=ReliabilityPolicy(int(q.reliability.value)),
                      durability=DurabilityPolicy(int(q.durability.value)))


def parse_lockstep(text: str | None) -> tuple[str, list[str]] | None:
    """``TRIGGER:REPLY[,REPLY]`` -> (trigger, replies); ValueError for a malformed one."""
    if not text:
        return None
    trigger, _, replies = text.partition(":")
    names = [r.strip() for r in replies.split(",") if r.strip()]
    if not trigger.startswith("/") or not names or not all(n.startswith("/") for n in names):
        raise ValueError(f"--lockstep {text!r}: expected /TRIGGER:/REPLY[,/REPLY...]")
    return trigger, names


def run(args: argparse.Namespace) -> int:
    """Run ``usscan replay``: publish the bag's messages on their topics with the bag's time.

    Args:
        args: the parsed options.

    Returns:
        0, or 1 when some ``--lockstep`` trigger got no reply within ``--reply-timeout``.

    Raises:
        ValueError: bad options, an unreadable bag, or topics it does not hold.
        FileNotFoundError: no such bag.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from rosgraph_msgs.msg import Clock

    from us_common.ros import qos

    if args.rate <= 0:
        raise ValueError(f"--rate must be > 0, got {args.rate}")
    lockstep = parse_lockstep(args.lockstep)
    if not args.bag.exists():
        raise FileNotFoundError(f"no such bag: {args.bag}")
    try:
        reader = AnyReader([args.bag])
        reader.open()
    except Exception as exc:  # noqa: BLE001 - any unreadable bag is the user's input error
        raise ValueError(f"{args.bag}: cannot read the bag ({type(exc).__name__}: {exc})") from None
    try:
        types = {c.topic: c.msgtype for c in reader.connections}
        chosen = [t for t in (args.topics or types) if t not in args.exclude]
        missing = [t for t in chosen if t not in types]
        if missing:
            raise ValueError(f"{args.bag} has no topic {', '.join(missing)} (it has {', '.join(sorted(types))})")
        if lockstep:
            trigger, replies = lockstep
            if trigger not in chosen:
                raise ValueError(f"--lockstep: {trigger} is not replayed")
            unknown = [r for r in replies if r not in types]
            if unknown:
                raise ValueError(f"--lockstep: the bag holds no {', '.join(unknown)}, so its type is unknown")
        connections = [c for c in reader.connections if c.topic in chosen]
        if not connections:
            raise ValueError(f"{args.bag}: nothing to replay")

        with observer("usscan_replay") as (node, executor):
            pubs = {}
            for conn in connections:
                if conn.topic not in pubs:
                    pubs[conn.topic] = node.create_publisher(message_class(conn.msgtype), conn.topic,
                                                             qos_profile(conn.ext.offered_qos_profiles))
            clock = None if args.no_clock else node.create_publisher(Clock, "/clock", qos.CLOCK)
            replies_seen: dict[str, int] = {}
            reply_subs = []
            if lockstep:
                deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                                  durability=DurabilityPolicy.VOLATILE)
                for topic in lockstep[1]:
                    replies_seen[topic] = 0
                    reply_subs.append(node.create_subscription(
                        message_class(types[topic]), topic,
                        lambda _m, t=topic: replies_seen.__setitem__(t, replies_seen[t] + 1), deep, raw=True))

            def lockstep_ready() -> bool:
                return not lockstep or (pubs[lockstep[0]].get_subscription_count() > 0
                                        and all(s.get_publisher_count() > 0 for s in reply_subs))

            everyone = [*pubs.values(), *([clock] if clock is not None else [])]
            deadline = time.monotonic() + args.wait
            while not (lockstep_ready() and all(p.get_subscription_count() > 0 for p in everyone)) \
                    and time.monotonic() < deadline:
                spin_for(executor, DISCOVERY_S)
            if not lockstep_ready():
                raise ValueError(f"--lockstep: no subscriber of {lockstep[0]} or no publisher of "
                                 f"{', '.join(lockstep[1])} within {args.wait:g} s")
            published, unanswered = _play(reader, connections, pubs, clock, executor, args, lockstep, replies_seen)
    finally:
        reader.close()
    counts = ", ".join(f"{t} {n}" for t, n in published.items())
    print(f"replayed {sum(published.values())} messages from {args.bag}: {counts}", file=sys.stderr)
    if unanswered:
        print(f"usscan replay: {unanswered} {lockstep[0]} message(s) got no reply on {', '.join(lockstep[1])} "
              f"within {args.reply_timeout:g} s", file=sys.stderr)
        return 1
    return 0


def _play(reader: Any, connections: list[Any], pubs: dict[str, Any], clock: Any, executor: Any,
          args: argparse.Namespace, lockstep: tuple[str, list[str]] | None,
          replies_seen: dict[str, int]) -> tuple[dict[str, int], int]:
    from rosgraph_msgs.msg import Clock

    published = dict.fromkeys(pubs, 0)
    unanswered = 0
    t0 = wall0 = None
    last_clock = -1
    clock_msg = Clock()
    for conn, stamp, raw in reader.messages(connections=connections):
        if t0 is None:
            t0, wall0 = stamp, time.monotonic()
        if not args.fast:
            delay = wall0 + (stamp - t0) * 1e-9 / args.rate - time.monotonic()
            if delay > 0:
                spin_for(executor, delay)
        if clock is not None and stamp > last_clock:
            clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(int(stamp), 1_000_000_000)
            clock.publish(clock_msg)
            last_clock = stamp
        before = dict(replies_seen)
        pubs[conn.topic].publish(bytes(raw))
        published[conn.topic] += 1
        if lockstep and conn.topic == lockstep[0]:
            deadline = time.monotonic() + args.reply_timeout
            while any(replies_seen[t] <= before[t] for t in replies_seen):
                if time.monotonic() > deadline:
                    unanswered += 1
                    break
                executor.spin_once(timeout_sec=0.01)
    return published, unanswered
