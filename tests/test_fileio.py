"""runtime/fileio.py: an atomic write leaves the whole new file or the old one."""

import os
import stat

import pytest

from motions_runtime.fileio import atomic_path, atomic_write_bytes, atomic_write_text


def test_atomic_write_replaces_and_keeps_the_mode(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    os.chmod(p, 0o640)
    atomic_write_text(p, "new\n")
    assert p.read_text() == "new\n"
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o640
    atomic_write_text(p, lambda fh: fh.write("fn\n"))
    assert p.read_text() == "fn\n"
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt", "b.bin"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert p.read_text() == "old"
    assert [x.name for x in tmp_path.iterdir()] == ["a.txt"]


def test_a_new_file_gets_the_umask_mode_not_mkstemps_0600(tmp_path):
    p = tmp_path / "new.txt"
    atomic_write_text(p, "x")
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o666 & ~mask
