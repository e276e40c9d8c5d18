"""Atomic output: results are written to a temporary name in the same folder, then renamed.

A run that fails half-way therefore never leaves a half-written ``trajectory.txt`` or
``stats.json`` behind: either the complete file exists, or none does.

* Files get the mode an ordinary ``open`` would give them (0666 less the umask), not the 0600
  of the temporary files they are written as.
* JSON never holds a bare ``NaN`` / ``Infinity`` (not JSON): non-finite floats are written as
  ``null`` (:func:`json_safe`).
* An output folder is checked before a run starts (:func:`check_output_dir`: it can be created
  and written); its staging folder (:func:`staged_outputs`) is named after the writing process,
  so a later run removes the staging folders that killed runs left behind, and a reused folder
  loses the files of the previous run that the new run does not write again.
"""
from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it onto ``path``.

    The temporary file is removed if the body raises.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, +-inf; also in NumPy scalars and arrays) replaced
    by ``None``, so that ``json.dumps`` writes ``null`` instead of the invalid bare ``NaN``."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def dumps(data: Any, **kwargs) -> str:
    """``json.dumps`` of :func:`json_safe` data (NumPy and Path values allowed), strict JSON."""
    return json.dumps(json_safe(data), default=_json_default, allow_nan=False, **kwargs)


def write_json(path: str | os.PathLike, data: Any) -> None:
    write_text(path, dumps(data, indent=2, sort_keys=False) + "\n")


def save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array)


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write a PNG (or any format OpenCV knows from the suffix) atomically."""
    import cv2

    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise OSError(f"could not encode image for {path}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


_STAGE_PREFIX = ".lsdflow-outputs."


def _os_message(exc: OSError) -> str:
    if exc.errno == errno.ENAMETOOLONG:
        return "file name too long"
    return exc.strerror or str(exc)


def check_output_dir(out_dir: str | os.PathLike, option: str = "--out") -> None:
    """Fail early (InputError naming ``option``) when ``out_dir`` cannot take a run's outputs:
    it exists and is not a folder, or it cannot be created or written (read-only, not
    permitted, a name too long, under /proc). Leaves nothing behind: what this creates to find
    out is removed again."""
    from .errors import InputError

    text = os.fspath(out_dir)
    if not str(text).strip():
        raise InputError(f"{option} is empty; name an output folder")
    out_dir = Path(out_dir)
    if Path(os.path.abspath(out_dir)).parts[1:2] in (("proc",), ("sys",), ("dev",)):
        raise InputError(f"{option} {out_dir}: not a place for output files (a kernel file system)")
    missing = []
    try:
        if out_dir.exists() and not out_dir.is_dir():
            raise InputError(f"{option} {out_dir} exists and is not a folder")
        p = out_dir
        while not (p.exists() or p.is_symlink()) and p != p.parent:
            missing.append(p)
            p = p.parent
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=_STAGE_PREFIX + "probe.", dir=out_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{option} {out_dir}: cannot write there ({_os_message(exc)})") from None
    finally:
        for m in missing:  # deepest first
            with contextlib.suppress(OSError):
                m.rmdir()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_stages(out_dir: Path) -> list[Path]:
    """Remove the staging folders in ``out_dir`` whose writing process no longer runs (a run
    killed while writing); return them. Folders of a live process are kept."""
    removed = []
    for d in Path(out_dir).glob(_STAGE_PREFIX + "*"):
        parts = d.name[len(_STAGE_PREFIX):].split(".")
        pid = int(parts[0]) if parts and parts[0].isdigit() else None
        if pid is not None and (pid == os.getpid() or _pid_alive(pid)):
            continue
        if d.is_dir():
            shutil.rmtree(d, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                d.unlink()
        removed.append(d)
    return removed


@contextlib.contextmanager
def staged_outputs(out_dir: str | os.PathLike, replaces: tuple[str, ...] = ()) -> Iterator[Path]:
    """All-or-nothing output folder: yield a staging folder inside ``out_dir``; on success move
    its files (and sub-folders' files) into ``out_dir``. On failure nothing new is left behind,
    and ``out_dir`` itself is removed again if this call created it.

    ``replaces``: the names (files or folders) a run of this kind may write at the top of
    ``out_dir``; on success those a previous run left there are removed first, so that a reused
    folder holds exactly this run's outputs (e.g. no keyframe files of a longer earlier run).
    Staging folders of killed runs are removed at the start."""
    from .errors import InputError

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output folder {out_dir} exists and is not a folder")
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_stages(out_dir)
        stage = Path(tempfile.mkdtemp(prefix=f"{_STAGE_PREFIX}{os.getpid()}.", suffix=".tmp",
                                      dir=out_dir))
    except OSError as exc:
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise InputError(f"output folder {out_dir}: cannot write there ({_os_message(exc)})") from None
    restore = _terminate_raises()
    try:
        yield stage
        for name in replaces:
            old = out_dir / name
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old)
            elif old.exists() or old.is_symlink():
                old.unlink()
        for f in sorted(stage.rglob("*")):
            if f.is_file():
                target = out_dir / f.relative_to(stage)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(f, target)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    finally:
        restore()
    shutil.rmtree(stage, ignore_errors=True)


def _terminate_raises():
    """While outputs are staged, SIGTERM (``kill``, a job scheduler's stop) raises SystemExit so
    that the staging folder is removed on the way out; returns the function that puts the
    previous handler back. (SIGKILL cannot be caught: the next run into the folder removes
    what it left, :func:`remove_stale_stages`.) Only the main thread may set handlers."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def on_term(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, on_term)
    return lambda: signal.signal(signal.SIGTERM, previous)
