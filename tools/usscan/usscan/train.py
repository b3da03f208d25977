"""``usscan train --bags DIR --out MODELDIR``: IProMP and IntervalIProMP from a folder of demonstration bags.

A thin command over `us_demonstrations.train_from_bags` (docs/demonstrations.md, "Training"):
every bag under DIR is read and cut, unusable ones are skipped with a one-line reason, the
parameters are selected by cross-validation, and MODELDIR gets ``iprompt.npz``, ``interval.npz``,
``training.json``, ``summary.md`` and ``summary.png``. No ROS context: it runs anywhere.
Exit code 2 with the reasons when fewer than 3 usable bags remain.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("--bags", required=True, type=Path, help="folder of bags (searched recursively), or one bag")
    parser.add_argument("--out", required=True, type=Path, help="folder for the model files and the summary")
    parser.add_argument("--folds", type=int, default=5,
                        help="cross-validation folds (default 5; leave-one-out with fewer demonstrations)")
    parser.add_argument("--quiet", action="store_true", help="only the skipped bags, the result and errors")


def run(args: argparse.Namespace) -> int:
    """Run ``usscan train``: fit IProMP and IntervalIProMP from the bags and write the models and summary.

    Args:
        args: the parsed options (``--bags``, ``--out``, ``--folds``, ``--quiet``).

    Returns:
        0.

    Raises:
        FileNotFoundError: no such folder of bags.
    """
    from us_demonstrations import train_from_bags

    if not args.bags.exists():
        raise FileNotFoundError(f"no such folder of bags: {args.bags}")
    started = time.monotonic()
    result = train_from_bags(args.bags, args.out, folds=args.folds, progress=not args.quiet,
                             log=lambda line: print(line, file=sys.stderr))
    for name, path in result.model_files.items():
        selection = result.selections[name]
        print(f"{name}: {path} ({', '.join(f'{k} = {v}' for k, v in dict(selection.params).items())}; "
              f"CV score {selection.score})")
    print(f"summary: {result.summary_md}, {result.summary_png}, {result.training_json}")
    print(f"{len(result.demonstrations)} demonstrations, {len(result.skipped)} bag(s) skipped, "
          f"{time.monotonic() - started:.1f} s")
    return 0
