"""write_atomic: whole files or nothing, with the permissions a plain open() would give."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from stampgen.errors import StampgenError
from stampgen.files import write_atomic


def test_new_file_gets_umask_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        out = write_atomic(tmp_path / "a.bs2", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644
    assert out.read_text() == "x"


def test_existing_mode_kept_and_no_temp_left(tmp_path: Path) -> None:
    target = tmp_path / "b.bin"
    target.write_bytes(b"old")
    target.chmod(0o600)
    write_atomic(target, b"new")
    assert target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["b.bin"]


def test_unwritable_folder_is_an_expected_error(tmp_path: Path) -> None:
    blocker = tmp_path / "plain-file"  # a folder that cannot exist, even for root
    blocker.write_text("")
    with pytest.raises(StampgenError, match="cannot write here"):
        write_atomic(blocker / "c.bs2", "x")


def test_target_is_a_folder_keeps_nothing_half_written(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    with pytest.raises(StampgenError, match="cannot write"):
        write_atomic(tmp_path / "d", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]
