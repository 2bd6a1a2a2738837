"""Atomic file writes: the one helper every writer of the project uses (glTF, BVH, PNG, the
training runs' weights and logs, the evaluation's reports), so that an output is either
the whole new file or the old one, never half of either.

The pattern: write into a temporary file in the destination's folder (same file system),
give it the mode the destination had (``mkstemp`` makes files 0600), then ``os.replace``
it over the destination. On any error, Ctrl-C included, the temporary file is removed and
the destination is untouched.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TextIO

__all__ = ["atomic_path", "atomic_write_text", "atomic_write_bytes"]


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends normally the temporary
    file replaces ``path``, otherwise it is removed and ``path`` is left as it was.

    ``suffix`` ends the temporary name (libraries such as numpy's ``savez`` add ``.npz``
    unless the name already ends with it). ``OSError`` from creating the temporary file
    propagates: callers turn it into their own typed error naming ``path``.
    """
    dst = Path(path)
    folder = dst.parent if str(dst.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=suffix, dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        try:
            mode = os.stat(dst).st_mode & 0o777 if dst.exists() else 0o666 & ~_umask()
            os.chmod(tmp, mode)
        except OSError:
            pass
        os.replace(tmp, dst)
    finally:
        if tmp.exists():
            try:
                tmp.unlink()
            except OSError:
                pass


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
