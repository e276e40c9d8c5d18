"""A small progress bar for long runs (stderr; redrawn in place on a terminal, sparse lines otherwise)."""
from __future__ import annotations

import sys
import time

from .imageio import STDERR_LOCK


class Progress:
    def __init__(self, total: int, label: str, stream=None, enabled: bool = True):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.done = 0
        self._last_line = -1.0

    def update(self, done: int | None = None, note: str = "") -> None:
        self.done = self.done + 1 if done is None else done
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        frac = self.done / self.total
        if self.tty:
            width = 30
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            line = (f"\r{self.label} [{bar}] {self.done}/{self.total} {rate:5.1f}/s "
                    f"eta {eta:4.0f}s {note}")
            with STDERR_LOCK:  # not inside another thread's capture of fd 2 (imageio)
                self.stream.write(line[:120].ljust(120) if len(line) < 120 else line[:120])
                if self.done >= self.total:
                    self.stream.write("\n")
                self.stream.flush()
        elif self.done >= self.total or now - self._last_line > 5.0:
            self._last_line = now
            with STDERR_LOCK:
                self.stream.write(f"{self.label}: {self.done}/{self.total} ({rate:.1f}/s) {note}\n")
                self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty and self.done < self.total:
            with STDERR_LOCK:
                self.stream.write("\n")
                self.stream.flush()
