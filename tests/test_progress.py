"""The progress bar never makes the tracking thread wait for another thread's stderr capture
(lsdflow.imageio.STDERR_LOCK, held around an image decode): an intermediate repaint is skipped
while the lock is busy; the last line waits for it, so it is neither lost nor captured."""
from __future__ import annotations

import io
import threading

import pytest

from lsdflow.imageio import STDERR_LOCK
from lsdflow.progress import Progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Pipe(io.StringIO):
    def isatty(self) -> bool:
        return False


@pytest.fixture
def lock_held_elsewhere():
    """STDERR_LOCK held by another thread (as the reader thread does during a decode) until the
    test calls the returned release(); the holder gives up by itself after 60 s."""
    held, release = threading.Event(), threading.Event()

    def hold():
        with STDERR_LOCK:
            held.set()
            release.wait(60)

    holder = threading.Thread(target=hold, daemon=True)
    holder.start()
    held.wait()

    def done():
        release.set()
        holder.join()
    yield done
    done()


@pytest.mark.parametrize("stream_type", [_Terminal, _Pipe])
def test_intermediate_repaint_is_skipped_while_another_thread_holds_the_lock(
        lock_held_elsewhere, stream_type):
    stream = stream_type()
    bar = Progress(3, "slam", stream=stream)
    bar.update(1)            # would wait for the holder's release (60 s) if it blocked
    assert stream.getvalue() == "" and bar.skipped == 1
    lock_held_elsewhere()
    bar.update(2)            # lock free again: drawn
    assert "slam" in stream.getvalue() and "2/3" in stream.getvalue() and bar.skipped == 1


@pytest.mark.parametrize("stream_type", [_Terminal, _Pipe])
def test_last_line_waits_for_the_lock_and_is_written_after_it(lock_held_elsewhere, stream_type):
    stream = stream_type()
    bar = Progress(2, "slam", stream=stream)
    writer = threading.Thread(target=lambda: bar.update(2))
    writer.start()
    writer.join(0.2)
    assert writer.is_alive() and stream.getvalue() == ""  # waiting, not written, not dropped
    lock_held_elsewhere()
    writer.join()
    assert "2/2" in stream.getvalue() and stream.getvalue().endswith("\n") and bar.skipped == 0


def test_close_of_an_unfinished_bar_ends_its_line():
    stream = _Terminal()
    bar = Progress(5, "slam", stream=stream)
    bar.update(1)
    bar.close()
    assert stream.getvalue().startswith("\rslam [") and stream.getvalue().endswith("\n")
