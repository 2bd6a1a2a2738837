"""The project's error types. Every error a user can cause is a ``MotionsError`` (a
``ValueError``) that names the file (when there is one), the field, and the problem."""

from __future__ import annotations

import os


class MotionsError(ValueError):
    """Base class of every error the project raises on bad input."""


class SkeletonError(MotionsError):
    """A skeleton or motion array is inconsistent (shapes, parents, names, NaN)."""


class SettingError(MotionsError):
    """An environment variable the runtime reads (e.g. ``MOTIONS_MAX_TEXT_BYTES``) has a value
    it cannot use: names the variable, the value and what it must be."""


class FormatError(MotionsError):
    """A file cannot be read or written: names the file and what is wrong with it."""

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


def read_json_file(path: str | os.PathLike, what: str):
    """Parse a JSON file; unreadable files and bad JSON raise ``FormatError`` naming the
    file, ``what`` it should have been, and the line of the syntax error."""
    import json

    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except OSError as e:
        raise FormatError(path, f"cannot read the {what}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise FormatError(path, f"not valid JSON: {e.msg} at line {e.lineno}") from None


class ImplausibleMotionError(FormatError):
    """A motion cannot be used as what it is used for (human motion with no upright pose
    to tell up from, a quadruped given as a human, degenerate legs): names the file or
    clip and what was measured."""
