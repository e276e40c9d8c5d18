"""OpenCL runtime: choosing a device and building the kernel programs.

Device choice, in order of precedence:

1. ``--device SPEC`` on the command line (or ``Runtime(device=SPEC)``);
2. the ``PYOPENCL_CTX`` environment variable (pyopencl's convention);
3. the device named by a tuning file of the project (``tuning/*.json``: the design point measured
   as best on this kind of machine), else the first PoCL CPU device, else the first device.

``SPEC`` is ``P`` or ``P:D`` (platform and device indices, as ``lsdflow devices`` lists them, and
as ``PYOPENCL_CTX`` takes them) or a case-insensitive substring of ``"<platform> / <device>"``,
e.g. ``pocl``, ``nvidia`` or ``rtx``. A spec that matches nothing raises :class:`DeviceError`
listing what exists.

Programs are real ``.cl`` files under ``kernels/``; tunable parameters reach them as ``-D``
options only (a documented table in each pipeline's launcher -> the build options -> checked in
the kernel with ``#error``). Headers (``#include "tracking/types.h"``, relative to ``kernels/``) are
inlined by :func:`flatten_source` before the build, with ``#line`` marks, so the program text and
the options name no folder: PoCL caches compiled binaries in ``$POCL_CACHE_DIR`` keyed by source
and options, and the same kernels then hit that cache from any checkout, an installed wheel or
CI's clone (with ``-I <folder>`` every new folder rebuilt every program). This module adds an
in-process cache so one program is built once per context and option set.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

# PoCL has two CPU drivers: "pthread" (all cores; a command costs ~0.1-0.2 ms of thread hand-off
# here) and "basic" (one core, runs in the calling thread, ~5 us per command). Expose both unless
# the user chose; this must happen before pyopencl first lists the platforms.
os.environ.setdefault("POCL_DEVICES", "pthread basic")

import pyopencl as cl  # noqa: E402

from .errors import DeviceError, InputError
from .resources import kernel_dir as _kernel_dir


@dataclass(frozen=True)
class DeviceInfo:
    platform_index: int
    device_index: int
    platform: str
    device: str
    version: str

    @property
    def spec(self) -> str:
        return f"{self.platform_index}:{self.device_index}"

    def __str__(self) -> str:
        return f"[{self.spec}] {self.platform} / {self.device} ({self.version})"


def list_devices() -> list[DeviceInfo]:
    """All OpenCL devices of all platforms, with the indices ``--device P:D`` takes."""
    out: list[DeviceInfo] = []
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        return out
    for pi, p in enumerate(platforms):
        try:
            devices = p.get_devices()
        except cl.Error:
            continue
        for di, d in enumerate(devices):
            out.append(DeviceInfo(pi, di, p.name.strip(), d.name.strip(), p.version.strip()))
    return out


def _resolve(spec: str, infos: list[DeviceInfo]) -> DeviceInfo:
    spec = spec.strip()
    parts = spec.split(":")
    if all(p.isdigit() for p in parts) and 1 <= len(parts) <= 2:
        pi = int(parts[0])
        di = int(parts[1]) if len(parts) == 2 else 0
        for info in infos:
            if info.platform_index == pi and info.device_index == di:
                return info
    else:
        needle = spec.lower()
        aliases = {"pocl": "portable computing language"}
        needle = aliases.get(needle, needle)
        for info in infos:
            if needle in f"{info.platform} / {info.device}".lower():
                return info
    listing = "\n  ".join(str(i) for i in infos) or "(no OpenCL platform found: install pyopencl[pocl])"
    raise DeviceError(f"unknown OpenCL device {spec!r}; available devices:\n  {listing}")


def select_device(spec: str | None = None, prefer: tuple[str, ...] = ()) -> cl.Device:
    """Return the device named by ``spec``, ``PYOPENCL_CTX`` or the default (see module doc).

    ``prefer``: device-name substrings tried in order when neither ``spec`` nor PYOPENCL_CTX is set.
    """
    infos = list_devices()
    if not infos:
        raise DeviceError(
            "no OpenCL device found; `pip install pyopencl[pocl]` provides a CPU device (PoCL)"
        )
    if spec is None:
        spec = os.environ.get("PYOPENCL_CTX") or None
    if spec is None:
        named = (i for p in prefer for i in infos if p and p.lower() in f"{i.platform} / {i.device}".lower())
        pocl = (i for i in infos if "portable computing language" in i.platform.lower())
        chosen = next(named, None) or next(pocl, infos[0])
    else:
        chosen = _resolve(spec, infos)
    return cl.get_platforms()[chosen.platform_index].get_devices()[chosen.device_index]


def describe(device: cl.Device) -> str:
    return f"{device.platform.name.strip()} / {device.name.strip()}"


def _format_define(name: str, value: object) -> str:
    if isinstance(value, bool):
        value = int(value)
    if isinstance(value, (float, np.floating)):
        return f"-D{name}={float(value)!r}f"
    return f"-D{name}={value}"


@dataclass
class Runtime:
    """An OpenCL context and in-order queue on one device, plus a program cache."""

    device_spec: str | None = None
    prefer: tuple[str, ...] = ()
    device: cl.Device = field(init=False)
    context: cl.Context = field(init=False)
    queue: cl.CommandQueue = field(init=False)
    _programs: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.device = select_device(self.device_spec, self.prefer)
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context)

    @property
    def name(self) -> str:
        return describe(self.device)

    def program(self, source_file: str, defines: Mapping[str, object] | None = None,
                kernel_dir: Path | None = None, options: tuple[str, ...] = ()) -> cl.Program:
        """Build ``kernels/<source_file>`` with ``-D`` options from ``defines`` (cached).

        ``kernel_dir``: another kernel tree laid out as ``kernels/`` (an A/B comparison of kernel
        versions, ``lsdflow bench --compare``); its headers are found there too."""
        defines = dict(defines or {})
        root = Path(kernel_dir) if kernel_dir is not None else _kernel_dir()
        key = (source_file, tuple(sorted(defines.items())), str(root), tuple(options))
        prg = self._programs.get(key)
        if prg is not None:
            return prg
        path = root / source_file
        if not path.is_file():
            raise FileNotFoundError(f"kernel source {path} is missing (is the installation complete?)")
        source = flatten_source(root, source_file)
        options = ["-w", *options] + [_format_define(k, v) for k, v in sorted(defines.items())]
        try:
            if kernel_dir is None:
                prg = cl.Program(self.context, source).build(options=options)
            else:  # the compiler's own lines ("22 errors generated.") would precede the error
                from .imageio import captured_stderr

                with captured_stderr():
                    prg = cl.Program(self.context, source).build(options=options)
        except cl.RuntimeError as exc:  # build failure: keep the compiler log, name the file
            if kernel_dir is not None:  # a user's kernel tree (bench --compare): their error
                raise InputError(f"kernel tree {root}: {_first_build_error(str(exc), path, root)}") from None
            raise RuntimeError(f"OpenCL build of {path} failed with {options}:\n{exc}") from exc
        self._programs[key] = prg
        return prg


def _first_build_error(log: str, path: Path, root: Path) -> str:
    """``FILE:LINE:COL: error: MESSAGE`` of the first compiler error in a build log (else the
    build failure of ``path``), for a one-line message; ``FILE`` as a path under ``root`` (the
    flattened source names files relative to the kernel tree)."""
    m = (re.search(r"^\s*(\S+?):(\d+:\d+): (?:fatal )?error: (.*)$", log, re.M)
         or re.search(r"^\s*error: (\S+?):(\d+:\d+): (.*)$", log, re.M))  # PoCL's form
    if m is None:
        return f"the OpenCL build of {path} failed"
    name = m.group(1)
    where = root / name if (root / name).is_file() else Path(name)
    return f"{where}:{m.group(2)}: error: {m.group(3).strip()}"


_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"[ \t]*(?://.*|/\*.*\*/[ \t]*)?$')
_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_DIRECTIVE = re.compile(r"^[ \t]*#[ \t]*(\w+)[ \t]*(\w*)")


def _include_guard(text: str) -> str | None:
    """The macro of an include guard around the whole of ``text`` (``#ifndef X`` / ``#define X``
    first, the ``#endif`` that closes it last, comments aside), else None."""
    lines = [ln for ln in _COMMENT.sub("", text).splitlines() if ln.strip()]
    if len(lines) < 3:
        return None
    first, second = _DIRECTIVE.match(lines[0]), _DIRECTIVE.match(lines[1])
    if not (first and second and first.group(1) == "ifndef" and second.group(1) == "define"
            and first.group(2) and first.group(2) == second.group(2)):
        return None
    depth = 0
    for k, line in enumerate(lines):
        d = _DIRECTIVE.match(line)
        if d and d.group(1) in ("if", "ifdef", "ifndef"):
            depth += 1
        elif d and d.group(1) == "endif":
            depth -= 1
            if depth == 0:
                return first.group(2) if k == len(lines) - 1 else None
    return None


def flatten_source(root: Path, source_file: str) -> str:
    """The text of ``root/source_file`` with every ``#include "NAME"`` of a file under ``root``
    replaced by that file's (flattened) text, as the preprocessor would include it, each piece
    marked with ``#line`` so compiler messages name the real file (relative to ``root``) and
    line. A header whose whole text sits in an include guard (``#ifndef X / #define X ...
    #endif``) is inlined once per program, as its guard would let it through once; ``#if``
    around an include still decides at build time. An include of a file not under ``root`` is
    left as it is. A cycle of includes raises."""
    return _flatten(root, source_file, (), set())


def _flatten(root: Path, source_file: str, stack: tuple[str, ...], guarded: set[str]) -> str:
    if source_file in stack:
        raise RuntimeError(f"kernel include cycle: {' -> '.join((*stack, source_file))}")
    text = (root / source_file).read_text()
    if _include_guard(text) is not None:
        if source_file in guarded:
            return f"/* {source_file}: already included */"
        guarded.add(source_file)
    out = [f'#line 1 "{source_file}"']
    for number, line in enumerate(text.splitlines(), start=1):
        m = _INCLUDE.match(line)
        if m and (root / m.group(1)).is_file():
            out.append(_flatten(root, m.group(1), (*stack, source_file), guarded))
            out.append(f'#line {number + 1} "{source_file}"')
        else:
            out.append(line)
    return "\n".join(out)


def kernel_path(source_file: str) -> Path:
    return _kernel_dir() / source_file


def default_runtime(device_spec: str | None = None, pipeline: str = "tracking") -> Runtime:
    """A Runtime on ``device_spec``, else on the device the project's tuning files for
    ``pipeline`` ("tracking" or "mapping") name as the default (see the module docstring)."""
    from .resources import tuning_dir
    from .params import tuning_files

    if pipeline == "mapping":
        from .mapping.params import MAPPING_PARAMS as table
    else:
        from .tracking.params import TRACKING_PARAMS as table
    prefer = tuple(dev for _, dev in tuning_files(table, tuning_dir()))
    return Runtime(device_spec, prefer)
