"""``usscan demo``: the whole story with small defaults, one command.

1. draw training placements and record one hand-guided demonstration bag on each
   (``usscan record``: sim, perception, admittance, clinician, recorder);
2. train the iProMP and the interval iProMP from those bags (``usscan train``);
3. draw new placements (another seed) and scan each with both learned methods, and the visual
   servo with ``--servo`` (``usscan evaluate``);
4. print the success table and where the bags, the models and the report are.

Each step is the command of the same name, run as its own process (the graph commands enter their
private network namespace themselves), so its progress bar and messages show as they come.
Everything goes under ``--out`` (default ``out/demo``): ``scenarios-train.json``, ``bags/``,
``models/``, ``scenarios-test.json``, ``evaluation/``. Exit code: that of the first step that fails
(2 bad input, 3 a node died; a demonstration that does not end centred is not a failure: training
skips its bag), else 0 whatever the scans' outcomes.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="folder for everything (default out/demo)")
    parser.add_argument("--demos", type=int, default=6, help="demonstrations to record and train on (default 6, >= 3)")
    parser.add_argument("--placements", type=int, default=3, help="new placements to scan (default 3)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the training placements; the test placements use seed + 1 (default 0)")
    parser.add_argument("--servo", action="store_true", help="also scan with the visual-servo baseline")
    parser.add_argument("--images", action="store_true",
                        help="keep the images in the bags (40 MB a bag instead of 2; not needed for training)")


def _step(title: str, argv: list[str], accept: tuple[int, ...] = (0,)) -> None:
    """Run ``usscan <argv>`` as a process; raise SystemExit with its code unless it is in ``accept``."""
    print(f"\n== {title}\n   usscan {' '.join(argv)}", file=sys.stderr, flush=True)
    code = subprocess.call([sys.executable, "-m", "usscan", *argv])
    if code not in accept:
        print(f"usscan demo: step '{title}' failed (exit code {code}); see its messages above", file=sys.stderr)
        raise SystemExit(code)


def run(args: argparse.Namespace) -> int:
    """Run ``usscan demo``: training placements, record, train, new placements, evaluate; print the result.

    Args:
        args: the parsed options (``--out``, ``--demos`` >= 3, ``--placements`` >= 1, ``--seed``,
            ``--servo``, ``--images``).

    Returns:
        0 (a failed step raises).

    Raises:
        ValueError: too few demonstrations or placements.
    """
    if args.demos < 3:
        raise ValueError(f"--demos must be >= 3 (training needs 3 usable demonstrations), got {args.demos}")
    if args.placements < 1:
        raise ValueError(f"--placements must be >= 1, got {args.placements}")
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    train_file, test_file = out / "scenarios-train.json", out / "scenarios-test.json"
    bags, models, evaluation = out / "bags", out / "models", out / "evaluation"
    start = time.monotonic()
    _step("1/5 training placements", ["scenarios", "--count", str(args.demos), "--seed", str(args.seed),
                                      "--prefix", "train", "--out", str(train_file)])
    _step("2/5 record the demonstrations", ["record", "--scenarios", str(train_file), "--out", str(bags),
                                            *([] if args.images else ["--no-images"])],
          accept=(0, 1))  # 1: some demonstrations did not end centred (training skips their bags)
    _step("3/5 train from the bags", ["train", "--bags", str(bags), "--out", str(models)])
    _step("4/5 new placements", ["scenarios", "--count", str(args.placements), "--seed", str(args.seed + 1),
                                 "--prefix", "test", "--out", str(test_file)])
    _step("5/5 scan the new placements", ["evaluate", "--scenarios", str(test_file), "--models", str(models),
                                          "--method", "all" if args.servo else "both", "--out", str(evaluation)])
    results = json.loads((evaluation / "results.json").read_text())
    print(f"\nusscan demo: done in {time.monotonic() - start:.0f} s")
    for method in dict.fromkeys(t["method"] for t in results["trials"]):
        mine = [t for t in results["trials"] if t["method"] == method]
        failures = ", ".join(f"{t['scenario']}: {t['reason']}" for t in mine if not t["success"]) or "none"
        print(f"  {method:9s} {sum(t['success'] for t in mine)}/{len(mine)} centred; "
              f"peak force {max(t['peak_force_n'] for t in mine):.1f} N; failures: {failures}")
    print(f"  bags:   {bags}\n  models: {models} (summary.md)\n  report: {evaluation / 'report.md'}")
    return 0
