"""Shared pytest set-up: make scripts/usscan_tools importable for the cross-package tests."""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
if str(ROOT / "scripts") not in sys.path:
    sys.path.insert(0, str(ROOT / "scripts"))
