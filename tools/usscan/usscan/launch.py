"""``usscan launch GRAPH.yaml``: start a node graph (see `orchestrator`) and keep it running.

It runs in a private network namespace (see `cli`); while it runs, other terminals can join that
namespace (`graphs`): ``scripts/usscan topics``, ``scripts/usscan echo TOPIC``,
``scripts/isolated --join=NAME [CMD ...]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .graphs import join_hint, registered
from .orchestrator import Graph, NodeDied, load_graph_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("graph", type=Path, help="YAML graph file (nodes: package, executable, params ...)")
    parser.add_argument("--log-dir", type=Path, default=Path("out/logs"), help="per-node logs (default out/logs)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop after this many wall-clock seconds (default 0: run until Ctrl-C)")
    parser.add_argument("--name", help="name to join the graph by (default: the graph file's stem)")


def run(args: argparse.Namespace) -> int:
    """Run ``usscan launch``: start the graph file's nodes and keep them running.

    Args:
        args: the parsed options (``graph``, ``--log-dir``, ``--duration`` s, ``--name``).

    Returns:
        0 when stopped (Ctrl-C or after ``--duration``), 1 when a node died, 128 + N when signal N
        (SIGTERM, SIGHUP) stopped it.
    """
    specs = load_graph_file(args.graph)
    graph = Graph(specs, args.log_dir)
    print(f"starting {len(specs)} nodes: {', '.join(s.label for s in specs)} (logs in {args.log_dir})",
          file=sys.stderr)
    with registered(args.name or args.graph.stem) as record, graph:
        print(join_hint(record.name), file=sys.stderr)
        t0 = time.monotonic()
        try:
            while args.duration <= 0 or time.monotonic() - t0 < args.duration:
                graph.check()
                time.sleep(0.2)
        except NodeDied as exc:
            print(f"usscan launch: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP (`cli.Terminated`: 128 + N)
            signum = getattr(exc, "signum", None)
            print(f"stopping ({exc})" if signum else "stopping", file=sys.stderr)
            if signum:
                return 128 + signum
    return 0
