"""Reading image files: the one helper every dataset reader uses (:func:`read_image`).

The file's bytes are read in Python and decoded with ``cv2.imdecode`` while the process's
standard error is captured: a corrupt file (a truncated PNG, a bad checksum, a damaged JPEG)
gives ``None``, on which the reader raises its one :class:`~lsdflow.errors.InputError` naming the
file, instead of the decoder's own ``libpng error: ...`` line on the terminal before the error. A
decoder that complains but still returns pixels (libjpeg on a truncated JPEG) counts as corrupt
too: the pixels would be partly made up.

Decoding is the same as ``cv2.imread`` with the same flags (same decoder, same conversion), so
readers that switched from ``imread`` deliver the same pixels.
"""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np



#: Held while file descriptor 2 is captured, and by lsdflow's writers to stderr that run while
#: another thread may be capturing (the progress bar, redrawn by the tracking thread while the
#: reader thread decodes the next PNG): a line written inside the capture window would be taken
#: for the decoder's complaint (a good image reported unreadable) and lost. Re-entrant. The
#: progress bar waits for it only for its last line: an intermediate repaint is skipped while
#: it is busy, so the tracking thread never waits on a decode.
STDERR_LOCK = threading.RLock()


@contextlib.contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Capture what native code writes to file descriptor 2 in the body; yields a list that
    holds the captured text afterwards. Holds :data:`STDERR_LOCK` throughout."""
    out: list[str] = []
    fd = 2  # C's stderr, whatever Python's sys.stderr is at the moment
    with STDERR_LOCK, tempfile.TemporaryFile() as tmp:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        saved = os.dup(fd)
        try:
            os.dup2(tmp.fileno(), fd)
            yield out
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace"))


def decode_image(data: bytes, flags: int = cv2.IMREAD_GRAYSCALE) -> np.ndarray | None:
    """Decode an encoded image (PNG, JPEG, ...) like ``cv2.imdecode``: None if it is empty, not
    an image, or corrupt (the decoder complained), and nothing printed on the terminal."""
    if not data:
        return None
    with captured_stderr() as noise:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None or noise[0].strip():
        return None
    return img


def read_image(path: str | os.PathLike, flags: int = cv2.IMREAD_GRAYSCALE) -> np.ndarray | None:
    """``cv2.imread(path, flags)``, but silent: None if the file is missing, unreadable, not an
    image or corrupt; the reader then raises its one-line InputError naming the file."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return None
    return decode_image(data, flags)
