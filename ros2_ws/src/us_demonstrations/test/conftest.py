"""Shared helpers of the us_demonstrations tests: synthetic bags in a temporary folder."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from us_demonstrations.synthetic import write_synthetic_demonstration


@pytest.fixture
def make_bag(tmp_path: Path) -> Callable[..., Path]:
    """make_bag(name, folder=None, **kwargs) -> the path of a synthetic bag under tmp_path / "bags"."""

    def make(name: str, folder: Path | None = None, **kwargs) -> Path:
        return write_synthetic_demonstration(folder or tmp_path / "bags", name, **kwargs)

    return make
