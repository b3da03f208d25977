"""``usscan topics``: the topics of a running graph, their types, publishers and measured rates.

Like ``ros2 topic list -v`` plus ``ros2 topic hz`` on every topic at once: an observer node
(`ros_probe`) waits up to ``--wait`` seconds to discover another node's endpoint (discovery takes
up to about a second), then listens for ``--listen`` seconds, subscribing (serialised, best effort, so it
matches every publisher and deserialises nothing) to each topic as it is discovered, and counts
the messages. The rate is (messages - 1) / (time between the first and the last one).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field

from .ros_probe import matching_qos, message_class, observer, publishers, spin_for, subscribers, type_names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("--graph", help="the running graph to join (default: the current private namespace, "
                                        "else the only running graph)")
    parser.add_argument("--listen", type=float, default=2.0,
                        help="seconds to measure the rates, once the graph is discovered (default 2)")
    parser.add_argument("--wait", type=float, default=5.0,
                        help="seconds to wait for the first topic of another node (default 5)")


@dataclass
class TopicStats:
    """Arrival times (monotonic clock, s) of the messages seen on one topic."""

    types: list[str]
    arrivals: list[float] = field(default_factory=list)

    def rate_hz(self) -> float | None:
        """Mean message rate over the messages seen; None with fewer than two."""
        if len(self.arrivals) < 2 or self.arrivals[-1] <= self.arrivals[0]:
            return None
        return (len(self.arrivals) - 1) / (self.arrivals[-1] - self.arrivals[0])


def format_table(rows: list[tuple[str, str, int, float | None]]) -> str:
    """Rows of (topic, types, publishers, rate in Hz or None) as an aligned text table."""
    header = ("topic", "type", "publishers", "rate")
    cells = [header] + [(t, ty, str(n), "-" if r is None else f"{r:.1f} Hz") for t, ty, n, r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(3)]
    return "\n".join(f"{a:<{widths[0]}}  {b:<{widths[1]}}  {c:>{widths[2]}}  {d}".rstrip() for a, b, c, d in cells)


def run(args: argparse.Namespace) -> int:
    """Run ``usscan topics``: list the running graph's topics, types, publishers and rates.

    Args:
        args: the parsed options (``--graph``, ``--listen`` s, ``--wait`` s).

    Returns:
        0, or 1 when no topic appears within ``--wait``.

    Raises:
        ValueError: ``--listen`` <= 0.
    """
    if args.listen <= 0:
        raise ValueError(f"--listen must be > 0 s, got {args.listen}")
    stats: dict[str, TopicStats] = {}
    with observer("usscan_topics") as (node, executor):
        give_up = time.monotonic() + args.wait
        while not any(publishers(node, n) or subscribers(node, n) for n in type_names(node)):
            if time.monotonic() > give_up:
                print(f"no topics within {args.wait:g} s: no graph runs in this network namespace "
                      "(--graph NAME joins a running one)", file=sys.stderr)
                return 1
            spin_for(executor, 0.1)
        deadline = time.monotonic() + args.listen
        while time.monotonic() < deadline:
            for name, types in type_names(node).items():
                if name in stats:
                    continue
                topic = stats[name] = TopicStats(types)
                if len(types) != 1:
                    continue
                try:
                    msg_type = message_class(types[0])
                except ValueError:
                    continue  # listed without a rate
                node.create_subscription(msg_type, name, lambda _msg, t=topic: t.arrivals.append(time.monotonic()),
                                         matching_qos([]), raw=True)
            spin_for(executor, min(0.2, max(0.0, deadline - time.monotonic())))
        rows = []
        for name in sorted(stats):
            others = len(publishers(node, name))
            if others or subscribers(node, name):  # not just this observer's own endpoints
                rows.append((name, ", ".join(stats[name].types), others, stats[name].rate_hz()))
    print(format_table(rows))
    print(f"(rates over {args.listen:g} s)")
    return 0
