"""A small dependency-free progress bar (rate and ETA) for the CLIs.

Library functions take a ``progress(done, total)`` callback and never print; the CLIs pass
``ProgressBar(...).update``. The bar writes to stderr and draws only when stderr is a
terminal, unless ``force=True``; piped, it is silent. With ``delay`` (seconds) it first
draws once that much time has passed, so work that ends sooner prints nothing.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _fmt_time(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    m, s = divmod(seconds, 60)
    h, m = divmod(m, 60)
    return f"{h:d}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class ProgressBar:
    """``bar = ProgressBar("sampling", total=50); bar.update(k, 50); bar.close()``."""

    def __init__(self, desc: str, total: int | None = None, *, unit: str = "it", stream: TextIO | None = None,
                 force: bool = False, width: int = 28, min_interval: float = 0.1, delay: float = 0.0):
        self.desc, self.total, self.unit = desc, total, unit
        self.stream = stream or sys.stderr
        self.enabled = force or (hasattr(self.stream, "isatty") and self.stream.isatty())
        self.width, self.min_interval, self.delay = width, min_interval, delay
        self._drawn = False
        self.start = time.perf_counter()
        self._last_draw = 0.0
        self.done = 0
        self.postfix = ""

    def update(self, done: int, total: int | None = None, postfix: str = "") -> None:
        self.done = done
        if total is not None:
            self.total = total
        if postfix:
            self.postfix = postfix
        now = time.perf_counter()
        if (self.enabled and now - self.start >= self.delay
                and (now - self._last_draw >= self.min_interval or done == self.total)):
            self._last_draw = now
            self._drawn = True
            self.stream.write("\r" + self.render(now))
            self.stream.flush()

    def render(self, now: float | None = None) -> str:
        now = time.perf_counter() if now is None else now
        elapsed = now - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        if self.total:
            frac = min(1.0, self.done / self.total)
            fill = int(frac * self.width)
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            bar = "#" * fill + "-" * (self.width - fill)
            eta_s = _fmt_time(eta) if eta == eta else "?"
            text = (f"{self.desc}: {frac:4.0%} |{bar}| {self.done}/{self.total} "
                    f"[{_fmt_time(elapsed)}<{eta_s}, {rate:.2f} {self.unit}/s]")
        else:
            text = f"{self.desc}: {self.done} {self.unit} [{_fmt_time(elapsed)}, {rate:.2f} {self.unit}/s]"
        return text + (f" {self.postfix}" if self.postfix else "")

    def close(self) -> None:
        if self.enabled and (self._drawn or time.perf_counter() - self.start >= self.delay):
            self.stream.write("\r" + self.render() + "\n")
            self.stream.flush()

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
