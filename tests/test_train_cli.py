"""usscan train: models and summaries from a folder of bags; corrupted, truncated and empty bags are
skipped with their reason; a folder without usable bags (or no folder) is a clear error (exit 2)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from us_demonstrations import BagWriter
from us_demonstrations.synthetic import write_synthetic_demonstration
from us_promp_core import IntervalIProMP, IProMP

pytestmark = pytest.mark.slow


def _train(bags: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "usscan", "train", "--bags", str(bags), "--out", str(out)],
                          capture_output=True, text=True, timeout=600)


def _broken_bags(folder: Path, good: Path) -> None:
    """A corrupted, a truncated, an empty (0-byte storage) bag and a bag without messages."""
    (folder / "corrupted.mcap").write_bytes(b"this is no MCAP file" * 10)
    mcap = next(good.glob("*.mcap"))
    (folder / "truncated.mcap").write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    (folder / "empty").mkdir()
    shutil.copy(good / "metadata.yaml", folder / "empty" / "metadata.yaml")
    (folder / "empty" / mcap.name).write_bytes(b"")
    BagWriter(folder, "no_messages").open().close()


def test_train_writes_both_models_and_skips_the_broken_bags(tmp_path):
    bags = tmp_path / "bags"
    good = [write_synthetic_demonstration(bags, f"demo_{i}", seed=i) for i in range(4)]
    _broken_bags(bags, good[0])
    done = _train(bags, tmp_path / "models")
    assert done.returncode == 0, done.stderr
    skipped = [line for line in done.stderr.splitlines() if line.startswith("skipped ")]
    assert len(skipped) == 4, done.stderr
    assert any("corrupted.mcap" in s and "corrupted bag" in s for s in skipped)
    assert any("truncated.mcap" in s and "truncated" in s for s in skipped)
    assert any("/empty:" in s and "seems to be empty" in s for s in skipped)
    assert any("no_messages:" in s and "empty bag (no messages)" in s for s in skipped)
    assert "4 demonstrations, 4 bag(s) skipped" in done.stdout
    models = tmp_path / "models"
    assert IProMP.load(models / "iprompt.npz") is not None and IntervalIProMP.load(models / "interval.npz") is not None
    for name in ("training.json", "summary.md", "summary.png"):
        assert (models / name).is_file() and str(models / name) in done.stdout


def test_no_usable_bag_is_a_clear_error(tmp_path):
    bags = tmp_path / "bags"
    good = write_synthetic_demonstration(tmp_path / "elsewhere", "demo")
    bags.mkdir()
    _broken_bags(bags, good)
    done = _train(bags, tmp_path / "models")
    assert done.returncode == 2
    assert "0 usable demonstration bag(s)" in done.stderr and "at least 3 needed" in done.stderr
    assert "corrupted bag" in done.stderr and not (tmp_path / "models" / "iprompt.npz").exists()
    missing = _train(tmp_path / "nothing", tmp_path / "models")
    assert missing.returncode == 2 and "no such folder" in missing.stderr
