"""Reading image files: the one helper every dataset reader uses (:func:`read_image`).

The file's bytes are read in Python and decoded with ``cv2.imdecode`` while the process's
standard error is captured: a corrupt file (a truncated PNG, a bad checksum, a damaged JPEG)
gives one :class:`~lsdflow.errors.InputError` naming the file and quoting the decoder's complaint,
instead of the decoder's own ``libpng error: ...`` line on the terminal before the error. A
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
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from .errors import InputError


@contextlib.contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Capture what native code writes to file descriptor 2 in the body; yields a list that
    holds the captured text afterwards."""
    out: list[str] = []
    fd = 2  # C's stderr, whatever Python's sys.stderr is at the moment
    with tempfile.TemporaryFile() as tmp:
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


def decode_image(data: bytes, flags: int = cv2.IMREAD_GRAYSCALE, name: str = "image") -> np.ndarray:
    """Decode an encoded image (PNG, JPEG, ...); InputError naming ``name`` if it is empty,
    not an image, or corrupt."""
    if not data:
        raise InputError(f"{name}: the file is empty")
    with captured_stderr() as noise:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    text = " ".join(line.strip() for line in noise[0].splitlines() if line.strip())
    if img is None or text:
        why = f" ({text})" if text else ""
        raise InputError(f"{name}: corrupt or not an image{why}")
    return img


def read_image(path: str | os.PathLike, flags: int = cv2.IMREAD_GRAYSCALE,
               name: str | None = None) -> np.ndarray:
    """``cv2.imread(path, flags)`` with one-line errors (module docstring); ``name`` is how the
    message names the file (default: its path)."""
    path = Path(path)
    name = name or str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{name} is missing or unreadable ({exc.strerror or exc})") from None
    return decode_image(data, flags, name)
