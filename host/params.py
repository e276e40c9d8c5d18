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
    }
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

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
            if isinstance(v, str) and v.strip().lstrip("-").isdigit():
                v = int(v)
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
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ParamError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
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


def tuning_files(table: ParamTable, folder: Path) -> list[tuple[Path, str]]:
    """(file, device) of every tuning file for ``table``'s pipeline in ``folder``: files marked
    ``"default": true`` first, then by name."""
    out, first = [], []
    for f in sorted(Path(folder).glob("*.json")):
        try:
            data = json.loads(f.read_text())
        except json.JSONDecodeError as exc:
            raise ParamError(f"{f}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
        if isinstance(data, dict) and data.get("format") == TUNING_FORMAT and \
                data.get("pipeline") == table.pipeline:
            (first if data.get("default") is True else out).append((f, str(data.get("device", ""))))
    return first + out


def find_tuning(table: ParamTable, folder: Path, device_name: str) -> Path | None:
    """The tuning file in ``folder`` whose ``device`` is contained in ``device_name``
    (case-insensitive), e.g. "Portable Computing Language / basic" matches the basic PoCL driver.
    Where several match, the most specific (longest ``device``) wins, so that a file measured on
    one CPU ("... / pthread-AMD EPYC") beats the driver's general file ("... / pthread"); among
    equally long ones, the order of :func:`tuning_files`."""
    best, best_len = None, -1
    for f, dev in tuning_files(table, folder):
        if dev and dev.lower() in device_name.lower() and len(dev) > best_len:
            best, best_len = f, len(dev)
    return best


def save_tuning(path: str | Path, table: ParamTable, values: Mapping[str, Any], device: str,
                measured: Mapping[str, float] | None = None) -> None:
    values = table.resolve(values, source="save_tuning")
    write_json(path, {
        "format": TUNING_FORMAT,
        "version": TUNING_VERSION,
        "pipeline": table.pipeline,
        "device": device,
        "params": values,
        "measured": dict(measured or {}),
    })
