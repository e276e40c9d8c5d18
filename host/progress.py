"""A small progress bar for long runs (stderr; redrawn in place on a terminal, sparse lines otherwise).

Writes go through :data:`lsdflow.imageio.STDERR_LOCK`, held while another thread captures file
descriptor 2 around an image decode (a line written inside that window would be taken for the
decoder's complaint: a good image reported unreadable). The bar is drawn by the tracking thread,
which must not wait for a decode (a few ms each time, for nothing but a repaint): an
intermediate repaint is skipped when the lock is busy (the next update draws the bar again), and
only the last line of a run (and :meth:`Progress.close`) waits for the lock, so it always
appears.
"""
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
        #: intermediate repaints skipped because another thread held the stderr lock
        self.skipped = 0

    def _write(self, text: str, wait: bool) -> bool:
        """Write ``text`` and flush, under :data:`STDERR_LOCK` (never inside another thread's
        capture of fd 2). ``wait=False``: give up at once when the lock is busy; returns whether
        it was written."""
        if not STDERR_LOCK.acquire(blocking=wait):
            self.skipped += 1
            return False
        try:
            self.stream.write(text)
            self.stream.flush()
        finally:
            STDERR_LOCK.release()
        return True

    def update(self, done: int | None = None, note: str = "") -> None:
        self.done = self.done + 1 if done is None else done
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        frac = self.done / self.total
        last = self.done >= self.total
        if self.tty:
            width = 30
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            line = (f"\r{self.label} [{bar}] {self.done}/{self.total} {rate:5.1f}/s "
                    f"eta {eta:4.0f}s {note}")
            line = line[:120].ljust(120) if len(line) < 120 else line[:120]
            self._write(line + ("\n" if last else ""), wait=last)
        elif last or now - self._last_line > 5.0:
            if self._write(f"{self.label}: {self.done}/{self.total} ({rate:.1f}/s) {note}\n",
                           wait=last):
                self._last_line = now

    def close(self) -> None:
        if self.enabled and self.tty and self.done < self.total:
            self._write("\n", wait=True)
