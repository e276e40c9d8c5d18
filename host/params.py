"""Tunable parameters: one declarative table per pipeline, and tuning-result files.

Parameters flow one way: the table (meaning, default, allowed values) -> validated values ->
``-D NAME=value`` build options -> checked again in the kernel with ``#error``. A tuning sweep's
result is a JSON file that the launchers read back through :func:`load_tuning`, which validates
every entry against the table; it is data, never pasted into source.

Tuning-result file (``tuning/*.json``)::

    {
      "format": "lsdflow-tuning",
      "version": 1,
      "pipeline": "tracking",
      "device": "Portable Computing Language / pthread-Intel(R) Xeon(R) Processor",
      "params": {"TRACK_BANKS": 4, "TRACK_UNROLL": 1, ...},
      "measured": {"track_ms_median": 5.1, ...},       (optional, free-form)
      "default": true                                  (optional: prefer this file's device
                                                         when no device is given)
      "fingerprint": {"cpu_family": "25", ...},        (optional: only on a device whose
                                                         fingerprint has these fields, see
                                                         lsdflow.fingerprint; written by
                                                         `lsdflow tune`)
      "image_size": "640x480"                          (optional: only for this input size)
    }
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .errors import InputError, ParamError
from .io import write_json

TUNING_FORMAT = "lsdflow-tuning"
TUNING_VERSION = 1


@dataclass(frozen=True)
class Param:
    """One tunable parameter.

    ``kind`` is ``"define"`` for a compile-time define passed to the kernels, or ``"host"`` for a
    choice the host makes (for example which program variant to build).
    """

    name: str
    default: int | str
    choices: tuple
    doc: str
    kind: str = "define"

    def __post_init__(self) -> None:
        if self.default not in self.choices:
            raise ValueError(f"{self.name}: default {self.default!r} not in {self.choices}")
        if self.kind not in ("define", "host"):
            raise ValueError(f"{self.name}: kind must be 'define' or 'host'")

    def check(self, value: Any, source: str) -> int | str:
        v = value
        if isinstance(self.default, int) and not isinstance(v, bool):
            # ASCII digits with at most one sign only: "--1" or "²" (str.isdigit accepts
            # superscripts that int() refuses) are not numbers of this table
            if isinstance(v, str) and re.fullmatch(r"[+-]?[0-9]+", v.strip()):
                v = int(v.strip())
            elif isinstance(v, float) and v.is_integer():
                v = int(v)
        if v not in self.choices:
            raise ParamError(
                f"{source}: {self.name} = {value!r} is not allowed; allowed values: "
                f"{', '.join(map(str, self.choices))} ({self.doc})"
            )
        return v


class ParamTable:
    """The parameters of one pipeline."""

    def __init__(self, pipeline: str, params: Sequence[Param], constraints: Sequence = ()):
        self.pipeline = pipeline
        self.params = {p.name: p for p in params}
        #: callables (values) -> error message or None, for rules across parameters
        self.constraints = tuple(constraints)

    def __iter__(self):
        return iter(self.params.values())

    def defaults(self) -> dict:
        return {p.name: p.default for p in self.params.values()}

    def resolve(self, values: Mapping[str, Any] | None = None, source: str = "parameters") -> dict:
        """Defaults overridden by ``values``, every value checked; raises ParamError."""
        out = self.defaults()
        for name, value in (values or {}).items():
            if name not in self.params:
                raise ParamError(
                    f"{source}: unknown {self.pipeline} parameter {name!r}; known: "
                    f"{', '.join(self.params)}"
                )
            out[name] = self.params[name].check(value, source)
        for rule in self.constraints:
            msg = rule(out)
            if msg:
                raise ParamError(f"{source}: {msg}")
        return out

    def defines(self, values: Mapping[str, Any]) -> dict:
        return {n: v for n, v in values.items() if self.params[n].kind == "define"}

    def markdown(self) -> str:
        rows = ["| parameter | default | allowed | meaning |", "|---|---|---|---|"]
        for p in self.params.values():
            allowed = ", ".join(map(str, p.choices))
            rows.append(f"| `{p.name}` | {p.default} | {allowed} | {p.doc} |")
        return "\n".join(rows)


def reduction_params(prefix: str, banks_doc: str, gather_doc: str, variant_doc: str
                     ) -> list[Param]:
    """The parameters every reduction pipeline (host/reduction.py) has, named ``{prefix}_*``:
    BANKS, UNROLL, FIXED_POINT, CU, GATHER (compile-time) and VARIANT (host); the docs that
    differ between pipelines are arguments. Use with :func:`banks_multiple_of_unroll`."""
    return [
        Param(f"{prefix}_BANKS", 16, (1, 2, 4, 8, 16, 32, 64),
              f"{banks_doc}; a multiple of {prefix}_UNROLL"),
        Param(f"{prefix}_UNROLL", 16, (1, 2, 4, 8, 16),
              "keypoints per loop iteration in every stage, as vector lanes"),
        Param(f"{prefix}_FIXED_POINT", 1, (0, 1),
              "frame cache in Q8.8 fixed point (1) or float (0)"),
        Param(f"{prefix}_CU", 2, tuple(range(1, 9)),
              "parallel pipelines (compute units), each taking a partition of the keypoints"),
        Param(f"{prefix}_GATHER", 0, (0, 1), gather_doc),
        Param(f"{prefix}_VARIANT", "dataflow", ("dataflow", "fused"), variant_doc, kind="host"),
    ]


def banks_multiple_of_unroll(prefix: str) -> Callable[[dict], str | None]:
    """The rule ``{prefix}_BANKS % {prefix}_UNROLL == 0`` (every bank has one owning lane)."""
    banks, unroll = f"{prefix}_BANKS", f"{prefix}_UNROLL"

    def rule(v: dict) -> str | None:
        if v[banks] % v[unroll]:
            return f"{banks} ({v[banks]}) must be a multiple of {unroll} ({v[unroll]})"
        return None

    return rule


def parse_overrides(items: Sequence[str], table: ParamTable, option: str = "--param") -> dict:
    """``NAME=VALUE`` strings from the command line (``option``, e.g. ``--param`` or
    ``--map-param``, which the error messages name) -> {NAME: checked value}.

    Only the given names are returned; cross-parameter rules are checked later, by ``resolve``
    on the merged values.
    """
    out = {}
    for item in items:
        if "=" not in item:
            raise ParamError(f"{option} expects NAME=VALUE, got {item!r}")
        k, v = (x.strip() for x in item.split("=", 1))
        if k not in table.params:
            raise ParamError(f"{option}: unknown {table.pipeline} parameter {k!r}; known: "
                             f"{', '.join(table.params)}")
        out[k] = table.params[k].check(v, option)
    return out


def load_tuning(path: str | Path, table: ParamTable) -> dict:
    """Read a tuning-result file and return its parameters, validated against ``table``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"tuning file {path} does not exist")
    data = _read_json(path)
    if not isinstance(data, dict):
        raise ParamError(f"{path}: expected a JSON object")
    if data.get("format") != TUNING_FORMAT:
        raise ParamError(f"{path}: field 'format' must be {TUNING_FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") != TUNING_VERSION:
        raise ParamError(f"{path}: field 'version' must be {TUNING_VERSION}, got {data.get('version')!r}")
    if data.get("pipeline") != table.pipeline:
        raise ParamError(
            f"{path}: field 'pipeline' is {data.get('pipeline')!r}, expected {table.pipeline!r}"
        )
    params = data.get("params")
    if not isinstance(params, dict):
        raise ParamError(f"{path}: field 'params' must be an object of NAME: value")
    return table.resolve(params, source=str(path))


def _read_json(path: Path) -> Any:
    """The JSON content of a tuning file; ParamError/InputError (naming it) when it cannot be
    read, is not UTF-8 (e.g. UTF-16), is not JSON, or nests too deeply to parse."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"tuning file {path} cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        hint = " (it looks like UTF-16)" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise ParamError(f"{path}: not UTF-8 text{hint}: byte {exc.start} is 0x{raw[exc.start]:02x}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParamError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise ParamError(f"{path}: not a tuning file: JSON nested too deeply") from None


def tuning_entries(table: ParamTable, folder: Path) -> list[tuple[Path, dict]]:
    """(file, parsed JSON) of every tuning file for ``table``'s pipeline in ``folder``: files
    marked ``"default": true`` first, then by name."""
    out, first = [], []
    for f in sorted(Path(folder).glob("*.json")):
        try:
            data = json.loads(f.read_text())
        except json.JSONDecodeError as exc:
            raise ParamError(f"{f}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
        if isinstance(data, dict) and data.get("format") == TUNING_FORMAT and \
                data.get("pipeline") == table.pipeline:
            (first if data.get("default") is True else out).append((f, data))
    return first + out


def tuning_files(table: ParamTable, folder: Path) -> list[tuple[Path, str]]:
    """(file, device) of every tuning file for ``table``'s pipeline in ``folder``: files marked
    ``"default": true`` first, then by name."""
    return [(f, str(data.get("device", ""))) for f, data in tuning_entries(table, folder)]


def _size_text(size) -> str | None:
    if size is None:
        return None
    if isinstance(size, str):
        return size.lower()
    return f"{int(size[0])}x{int(size[1])}"


def find_tuning(table: ParamTable, folder: Path, device_name: str,
                fingerprint: Mapping[str, Any] | None = None, size=None) -> Path | None:
    """The tuning file in ``folder`` whose ``device`` is contained in ``device_name``
    (case-insensitive), e.g. "Portable Computing Language / basic" matches the basic PoCL driver.

    A file may also carry a ``fingerprint`` (lsdflow.fingerprint: driver version, CPU vendor,
    family, model, ...) and an ``image_size`` ("640x480"); it then applies only to a device whose
    fingerprint has every field it names and to that input size (``size``: (width, height) or
    "WxH"; unknown: such files do not apply). Files without them (the hand-written ones) match by
    ``device`` alone, as before. Ranking: a fingerprint match first, then an image-size match,
    then the most specific (longest) ``device``, so that a file measured on one CPU ("... /
    pthread-AMD EPYC") beats the driver's general file ("... / pthread"); among equal ones, the
    order of :func:`tuning_entries`."""
    from .fingerprint import matches

    want_size = _size_text(size)
    best, best_rank = None, None
    for f, data in tuning_entries(table, folder):
        dev = str(data.get("device", ""))
        if not dev or dev.lower() not in device_name.lower():
            continue
        fp = data.get("fingerprint")
        if isinstance(fp, dict) and fp and not matches(fp, fingerprint):
            continue
        file_size = data.get("image_size")
        if file_size is not None and str(file_size).lower() != want_size:
            continue
        rank = (bool(fp), file_size is not None, len(dev))
        if best_rank is None or rank > best_rank:
            best, best_rank = f, rank
    return best


def resolve_params(table: ParamTable, tuning, overrides: Sequence[str], device_name: str,
                   option: str = "--param", fingerprint: Mapping[str, Any] | None = None,
                   size=None, folder: Path | None = None, used: dict | None = None) -> dict:
    """Table defaults <- tuning file <- ``NAME=VALUE`` overrides (what ``run``/``bench`` use).

    The tuning file is ``tuning`` if given, else :func:`find_tuning` in ``folder`` (default: the
    package's tuning/) for ``device_name``, ``fingerprint`` and ``size``; none: the defaults.
    ``used[pipeline]`` is set to the file used (or None)."""
    values = table.defaults()
    if tuning is None:
        if folder is None:
            from .resources import tuning_dir

            folder = tuning_dir()
        tuning = find_tuning(table, folder, device_name, fingerprint, size)
    if tuning is not None:
        values = load_tuning(tuning, table)
    if used is not None:
        used[table.pipeline] = str(tuning) if tuning is not None else None
    values.update(parse_overrides(overrides, table, option))
    return table.resolve(values, source="parameters")


def save_tuning(path: str | Path, table: ParamTable, values: Mapping[str, Any], device: str,
                measured: Mapping[str, Any] | None = None,
                fingerprint: Mapping[str, Any] | None = None, size=None) -> None:
    """Write a tuning file (module docstring); ``fingerprint`` / ``size`` key it to one kind of
    device and one input size (:func:`find_tuning`)."""
    values = table.resolve(values, source="save_tuning")
    data = {
        "format": TUNING_FORMAT,
        "version": TUNING_VERSION,
        "pipeline": table.pipeline,
        "device": device,
        "params": values,
        "measured": dict(measured or {}),
    }
    if fingerprint:
        data["fingerprint"] = dict(fingerprint)
    if size is not None:
        data["image_size"] = _size_text(size)
    write_json(path, data)
