"""check_output_folder: a recording's folder is made and checked (writable, room) before anything records."""
from __future__ import annotations

import shutil
from collections import namedtuple
from pathlib import Path

import pytest

from us_demonstrations import output_folder
from us_demonstrations.output_folder import check_output_folder


def test_a_missing_folder_is_made_and_a_writable_one_with_room_passes(tmp_path: Path) -> None:
    folder = check_output_folder(tmp_path / "a" / "b", 1024)
    assert folder.is_dir() and list(folder.iterdir()) == []  # the write test leaves nothing behind


def test_an_unwritable_folder_is_named_with_the_problem(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(ValueError, match=rf"{blocker}/bags: cannot write bags there .*choose another"):
        check_output_folder(blocker / "bags", 1024)  # (root ignores permission bits: a file in the way)


def test_a_full_disk_is_refused_with_what_is_free_and_needed(tmp_path: Path, monkeypatch) -> None:
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(output_folder.shutil, "disk_usage", lambda _p: usage(10 * 2**20, 9 * 2**20, 2**20))
    with pytest.raises(ValueError, match=r"1 MB free, the recording needs about 160 MB"):
        check_output_folder(tmp_path, 2 * output_folder.BAG_BYTES_WITH_IMAGES)
    assert shutil.disk_usage is output_folder.shutil.disk_usage
