"""``usscan``: one entry point, one sub-command per task.

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``. The module is imported only when its sub-command is parsed (`CommandParser`),
so ``--help`` is fast and a broken optional dependency only breaks its own command.

Commands that open a ROS context run in a private network namespace: the command re-executes
itself through ``scripts/isolated`` unless it already runs in the right one (`namespace_prefix`).
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from dataclasses import dataclass
from typing import Any, Literal, Sequence

from . import graphs
from .netns import current_netns, in_private_netns, isolated_script

NetnsMode = Literal["private", "graph"]
_REEXEC_MARK = "US_SCAN_NETNS_REEXEC"


@dataclass(frozen=True)
class Command:
    """A sub-command: its module, one-line help, and where it runs.

    ``netns``: None runs where it is called; ``"private"`` runs in a private network namespace
    (the current one if it is private, else a fresh one); ``"graph"`` runs in the namespace of a
    running graph (``--graph NAME``, else the current one if private, else the only running graph).
    """

    module: str
    help: str
    netns: NetnsMode | None = None


COMMANDS: dict[str, Command] = {
    "demo": Command("usscan.demo", "the whole story with small defaults: record demonstrations, train, scan new "
                    "placements with both methods, print the success table"),
    "study": Command("usscan.study", "the paper's simulation study (Sec. V-A, Fig. 5): iProMP vs interval iProMP"),
    "render-dataset": Command("us_sim_bridge.render_dataset",
                              "render a labelled image set (BUSI layout) for a scenario file"),
    "scenarios": Command("us_sim_bridge.scenario_cli", "draw random scenarios with a seed into a scenario file"),
    "train-seg": Command("us_perception.train", "train the U-Net seroma segmenter (simulated or BUSI-layout data)"),
    "launch": Command("usscan.launch", "start a graph of nodes from a YAML file, each as its own process",
                      netns="private"),
    "topics": Command("usscan.topics", "list the topics of the running graph: types, publishers, rates",
                      netns="graph"),
    "record": Command("usscan.record", "record one demonstration bag per scenario (sim, perception, admittance, "
                      "clinician, recorder)", netns="private"),
    "replay": Command("usscan.replay", "publish a bag's messages back on their topics, with /clock from the bag",
                      netns="graph"),
    "train": Command("usscan.train", "train IProMP and IntervalIProMP from a folder of demonstration bags"),
    "scan": Command("usscan.scan_cmd", "one autonomous scan of one placement (sim, perception, admittance, "
                    "navigator), judged from the sim's ground truth", netns="private"),
    "evaluate": Command("usscan.evaluate_cmd", "scan every placement of a scenario file with each method: results.json, "
                        "Table I, report, plots", netns="private"),
    "soak": Command("usscan.soak_cmd", "endurance: scans for N sim minutes; RSS, latency, verdict", netns="private"),
    "learning-curve": Command("usscan.scan.learning_curve", "success against the number of demonstrations (5, 10, "
                              "25, 50): nested training sets, paired placements, ROS-free closed loop"),
    "echo": Command("usscan.echo", "print the messages of one topic of the running graph, one line each",
                    netns="graph"),
}


class CommandParser(argparse.ArgumentParser):
    """A sub-command's parser that imports its module and adds its options when first used."""

    def __init__(self, *args: Any, command: Command | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._command = command

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None) -> tuple[argparse.Namespace, list[str]]:
        """Import the sub-command's module and add its options on first use, then parse as argparse does.

        Args:
            args: the arguments (default ``sys.argv[1:]``).
            namespace: the namespace to fill (default a new one).

        Returns:
            (namespace, the arguments not recognised); ``func`` is the module's ``run``.
        """
        if self._command is not None:
            module = importlib.import_module(self._command.module)
            module.add_arguments(self)
            self.set_defaults(func=module.run)
            self._command = None
        return super().parse_known_args(args, namespace)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser, one sub-parser per entry of `COMMANDS`."""
    parser = argparse.ArgumentParser(prog="usscan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=CommandParser)
    for name, command in COMMANDS.items():
        sub.add_parser(name, help=command.help, description=command.help, command=command)
    return parser


def namespace_prefix(mode: NetnsMode, graph_name: str | None = None) -> list[str]:
    """The ``scripts/isolated`` command line to re-execute through, or [] to run here.

    Args:
        mode: where the command runs (see `Command`).
        graph_name: the graph asked for with ``--graph``, if any.

    Raises:
        ValueError: mode "graph" and no (or no single) running graph to join.
    """
    if os.environ.get("US_SCAN_NO_NETNS") == "1":
        return []
    if mode == "graph" and (graph_name is not None or not in_private_netns()):
        record = graphs.find(graph_name)
        if record.netns == current_netns():
            return []
        return [str(isolated_script()), f"--join={record.name}"]
    return [] if in_private_netns() else [str(isolated_script())]


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C, so that every running graph is stopped (its node
    processes run in sessions of their own and would otherwise be left behind) and an evaluation
    writes the trials done so far."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_terminated(signum: int, _frame: object) -> None:
    raise Terminated(signum)


def main(argv: list[str] | None = None) -> int:
    """Run ``usscan`` with ``argv`` (default ``sys.argv[1:]``), re-executing in the private network
    namespace first when the sub-command needs one.

    Args:
        argv: the command line without the program name.

    Returns:
        The exit code: the sub-command's, 2 for no command or a ValueError / FileNotFoundError (the
        message printed), 130 on Ctrl-C, 128 + N on signal N (SIGTERM, SIGHUP).
    """
    # Ctrl-C / SIGINT raise KeyboardInterrupt even when started as a background job, whose shell
    # left SIGINT ignored: the graceful stop of a graph (and of its nodes, which inherit it) needs it
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, _raise_terminated)
    argv = list(sys.argv[1:] if argv is None else argv)
    reexecuted = os.environ.pop(_REEXEC_MARK, None) is not None
    parser = build_parser()
    if not argv:
        parser.print_help()
        return 2
    args = parser.parse_args(argv)
    command = COMMANDS[args.command]
    try:
        if command.netns is not None:
            prefix = namespace_prefix(command.netns, getattr(args, "graph", None))
            if prefix and reexecuted:
                raise RuntimeError(f"usscan {args.command}: still outside the private namespace after {prefix}")
            if prefix:
                sys.stdout.flush()
                os.environ[_REEXEC_MARK] = "1"
                os.execv(prefix[0], [*prefix, sys.executable, "-m", "usscan", *argv])
        return int(args.func(args) or 0)
    except Terminated as exc:
        print(f"terminated ({exc})", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError) as exc:
        print(f"usscan {args.command}: error: {exc}", file=sys.stderr)
        return 2
