"""Checking a recording's output folder before anything is recorded: writable, with room for the bags."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

#: about what one demonstration bag takes (the test suite's 12-16 s demonstrations: 44-56 MB with images)
BAG_BYTES_WITH_IMAGES = 80 * 2**20
BAG_BYTES_WITHOUT_IMAGES = 8 * 2**20


def check_output_folder(path: str | os.PathLike, need_bytes: int) -> Path:
    """Create ``path`` if missing and check that a file can be written there and ``need_bytes`` are free.

    Args:
        path: the folder the bags go in.
        need_bytes: the room the recording needs (bytes).

    Returns:
        The folder (created).

    Raises:
        ValueError: the folder cannot be created or written to, or its file system has less room than
            needed; the message names the folder, the problem and what to do.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise ValueError(f"{path}: cannot write bags there ({exc.strerror or exc}); choose another output "
                         f"folder") from None
    free = shutil.disk_usage(path).free
    if free < need_bytes:
        raise ValueError(f"{path}: {free / 2**20:.0f} MB free, the recording needs about {need_bytes / 2**20:.0f} MB; "
                         f"free some space or choose another output folder")
    return path
