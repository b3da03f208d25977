"""``usscan scenarios``: draw random scenarios with a seed into a scenario file."""
from __future__ import annotations

import argparse
from pathlib import Path

from .scenario import generate_scenarios, load_scenarios, save_scenarios


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("--count", type=int, default=20, help="number of scenarios (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--prefix", default="s", help="scenario name prefix (default 's')")
    parser.add_argument("--out", required=True, type=Path, help="scenario file to write (JSON)")
    parser.add_argument("--no-reach-check", action="store_true",
                        help="keep starts the simulated arm cannot reach (default: draw again)")


def run(args: argparse.Namespace) -> int:
    """Run the command with the parsed ``args``; returns the exit code (0 on success)."""
    accept = None
    if not args.no_reach_check:
        from .world import SimConfig, SimWorld

        accept = SimWorld(SimConfig()).is_reachable
    scenarios = generate_scenarios(args.count, args.seed, prefix=args.prefix, accept=accept)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_scenarios(args.out, scenarios)
    load_scenarios(args.out)  # the file we wrote must read back
    print(f"wrote {len(scenarios)} scenarios (seed {args.seed}) to {args.out}")
    return 0
