"""Atomic file writes: the one helper every writer of the project uses (glTF, BVH, PNG, the
training runs' weights and logs, the evaluation's reports), so that an output is either
the whole new file or the old one, never half of either.

The pattern: write into a temporary file in the destination's folder (same file system),
give it the mode the destination had (it is created 0600), then ``os.replace``
it over the destination. On any error, Ctrl-C included, the temporary file is removed and
the destination is untouched.
"""

from __future__ import annotations

import os
import secrets
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TextIO

__all__ = ["atomic_path", "atomic_write_text", "atomic_write_bytes", "check_writable"]


#: random hex digits in a temporary file's name (48 bits: no two writers meet)
_TMP_HEX = 12
#: how a temporary file is created: new (never an existing file or a link), 0600 until done
_TMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)


def _name_max(folder: Path) -> int:
    """The longest file name (bytes) the file system of ``folder`` takes (255 where unknown)."""
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def _tmp_name(dst: Path, suffix: str, name_max: int) -> str:
    """A fresh temporary name ``.<dst name>.<hex><suffix>`` for ``dst``, its ``dst`` part
    shortened (on a character boundary) so that the whole stays within ``name_max`` bytes:
    a legal 251-255-byte output name still gets a temporary file beside it."""
    rand = secrets.token_hex(_TMP_HEX // 2)
    room = name_max - len(os.fsencode(f"..{rand}{suffix}"))
    stem = dst.name
    while stem and len(os.fsencode(stem)) > room:
        stem = stem[:-1]
    return f".{stem}.{rand}{suffix}"


def check_writable(path: str | os.PathLike, suffix: str = ".tmp") -> None:
    """Raise ``OSError`` unless ``path`` can be written by :func:`atomic_path`, checked
    without touching ``path``: its name fits the folder's file system (``ENAMETOOLONG``
    otherwise) and the temporary file ``atomic_path`` would make can be created there (it
    is created and removed). Callers check their outputs with it before any long work."""
    import errno

    dst = Path(path)
    folder = dst.parent if str(dst.parent) else Path(".")
    if len(os.fsencode(dst.name)) > _name_max(folder):
        raise OSError(errno.ENAMETOOLONG, f"the file name is {len(os.fsencode(dst.name))} bytes long, over the "
                                          f"file system's {_name_max(folder)}", str(dst))
    tmp = folder / _tmp_name(dst, suffix, _name_max(folder))
    try:
        os.close(os.open(tmp, _TMP_FLAGS, 0o600))
    finally:
        try:
            os.unlink(tmp)
        except OSError:
            pass


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends normally the temporary
    file replaces ``path``, otherwise it is removed and ``path`` is left as it was.

    ``suffix`` ends the temporary name (libraries such as numpy's ``savez`` add ``.npz``
    unless the name already ends with it). ``OSError`` from creating the temporary file
    propagates: callers turn it into their own typed error naming ``path``.

    The temporary file's name is chosen before it is created and it is created inside the
    ``try`` whose ``finally`` removes it, so a signal (SIGTERM, Ctrl-C) at any instant leaves
    no temporary file. The new file takes the mode of the file it replaces when that is a
    regular file, else ``0666 & ~umask`` (never the mode of a device or other special file
    the destination links to).
    """
    dst = Path(path)
    folder = dst.parent if str(dst.parent) else Path(".")
    name_max = _name_max(folder)
    tmp: Path | None = None
    try:
        for _ in range(100):
            tmp = folder / _tmp_name(dst, suffix, name_max)  # named before it exists: removed below
            try:
                os.close(os.open(tmp, _TMP_FLAGS, 0o600))
                break
            except FileExistsError:
                tmp = None
        else:
            raise FileExistsError(f"{folder}: no free temporary name for {dst.name}")
        yield tmp
        try:
            os.chmod(tmp, _mode_for(dst))
        except OSError:  # a file system without permission bits
            pass
        os.replace(tmp, dst)
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:  # replaced (gone), or never created
                pass


def _mode_for(dst: Path) -> int:
    """The permission bits a new file replacing ``dst`` gets: those of ``dst`` when it is (or
    links to) a regular file, else ``0666 & ~umask``."""
    import stat

    try:
        st = os.stat(dst)
    except OSError:
        st = None
    if st is not None and stat.S_ISREG(st.st_mode):
        return st.st_mode & 0o777
    return 0o666 & ~_umask()


def atomic_write_text(path: str | os.PathLike, write: Callable[[TextIO], None] | str) -> None:
    """Write a UTF-8 text file atomically: ``write`` is the text, or a function that fills
    the open file (``\\n`` line ends on every platform)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            if isinstance(write, str):
                fh.write(write)
            else:
                write(fh)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write a binary file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
