"""Reading a text file (JSON, YAML) with errors that name the file: one place for every text reader."""
from __future__ import annotations

import os
from pathlib import Path


def read_text(path: str | os.PathLike, what: str = "file") -> str:
    """The UTF-8 text of ``path``.

    Args:
        path: the file.
        what: what the file should be, for the error ("scenario file", "graph file", ...).

    Returns:
        Its text.

    Raises:
        FileNotFoundError: no such file (naming it).
        ValueError: a folder, unreadable, or not UTF-8 text (a binary or corrupted file), naming the
            file, the problem and where it is.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such {what}")
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a {what}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text {what} (byte {exc.start} of {len(data)} is not UTF-8: "
                         f"binary or corrupted)") from None
