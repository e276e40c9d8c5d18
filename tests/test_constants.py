"""The LSD-SLAM constants: host/constants.py and kernels/common/lsd_constants.h against a literal
table transcribed from the facts sheet (tests/lsd_facts_table.py), and against each other.

Agreement of the two files alone would let a wrong value typed into both pass; the table is a
third, independent transcription of shared/reference/lsd-slam-facts.md, with section numbers.
LSD-SLAM values kept elsewhere (the Sim(3) and permaref tracker settings, the pose graph's Huber
widths, a kernel's own #define) are held to the table's ELSEWHERE rows.

A float define (``1.5f``) is what the kernels compute with, so it must equal the table value
rounded to float32 (``0.005625f``); an integer define (``5``, ``(-1)``) must equal an integer
exactly. A host float must be the table value to float64 rounding (``0.075 ** 2`` is
0.005624999999999999, the sheet's 0.005625 to 1 ulp) and round to the same float32.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

import importlib

from lsd_facts_table import ELSEWHERE, FACTS, PROJECT_CHOICES
from lsdflow import constants
from lsdflow.resources import kernel_dir

HEADER = kernel_dir() / "common" / "lsd_constants.h"
_DEFINE = re.compile(r"^#define LSD_(\w+)[ \t]+(\S+)", re.MULTILINE)
_FLOAT = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?f")
_INT = re.compile(r"\(?([-+]?\d+)\)?")

FACT = {name: (value, section) for name, value, section in FACTS}
CHOICE = {name: (value, why) for name, value, why in PROJECT_CHOICES}
PINNED = {name: value for name, (value, _) in (FACT | CHOICE).items()}


def _header_constants() -> dict[str, float | int]:
    """NAME -> value of every `#define LSD_<NAME> <value>` (the include guard has no value)."""
    out: dict[str, float | int] = {}
    for name, value in _DEFINE.findall(HEADER.read_text()):
        if _FLOAT.fullmatch(value):
            out[name] = float(value[:-1])
        elif m := _INT.fullmatch(value):
            out[name] = int(m[1])
        else:
            raise AssertionError(f"{HEADER}: LSD_{name} = {value!r} is neither a float literal"
                                 " like 1.5f nor an integer")
    return out


def _host_constants() -> dict[str, object]:
    """Every public UPPER_CASE constant of lsdflow.constants."""
    return {k: v for k, v in vars(constants).items() if re.fullmatch(r"[A-Z][A-Z0-9_]*", k)}


def _same(host, table) -> bool:
    """host equals the table value: exactly for ints and tuples of ints, to float64 rounding
    (and the same float32) for floats."""
    if isinstance(table, tuple):
        return (isinstance(host, tuple) and len(host) == len(table)
                and all(_same(h, t) for h, t in zip(host, table)))
    if isinstance(table, int):
        return isinstance(host, int) and not isinstance(host, bool) and host == table
    return bool(isinstance(host, float) and np.float32(host) == np.float32(table)
                and abs(host - table) <= 4 * np.spacing(abs(table)))


# ------------------------------------------------------------------- the table itself ----
def test_table_rows_are_unique_and_cite_a_section():
    names = [row[0] for row in FACTS + PROJECT_CHOICES]
    assert len(names) == len(set(names)), "a constant listed twice"
    for name, _, section in FACTS:
        assert re.fullmatch(r"§\d+(\.\d+)*(, §\d+(\.\d+)*)*", section), (name, section)
    for name, _, why in PROJECT_CHOICES:
        assert len(why) > 20, f"{name}: a project choice needs its reason"


def test_every_host_constant_is_in_the_facts_table_or_a_listed_project_choice():
    unclassified = sorted(set(_host_constants()) - set(PINNED))
    assert not unclassified, (f"lsdflow.constants has {unclassified}, in neither FACTS nor "
                              "PROJECT_CHOICES of tests/lsd_facts_table.py")


def test_every_table_constant_exists_in_the_host():
    missing = sorted(set(PINNED) - set(_host_constants()))
    assert not missing, f"tests/lsd_facts_table.py lists {missing}, lsdflow.constants lacks them"


# --------------------------------------------------------- host and kernel vs the table ----
@pytest.mark.parametrize("name", sorted(PINNED))
def test_host_constant_equals_the_facts_sheet(name):
    host = getattr(constants, name)
    where = (f"lsdflow.constants.{name} = {host!r}, facts sheet "
             f"{FACT[name][1] if name in FACT else '(project choice)'}: {PINNED[name]!r}")
    assert _same(host, PINNED[name]), where


def test_header_defines_the_tracking_constants():
    assert {"MAX_DIFF_CONSTANT", "MAX_DIFF_GRAD_MULT", "CAMERA_PIXEL_NOISE2", "VAR_WEIGHT",
            "HUBER_D_SE3"} <= set(_header_constants())


@pytest.mark.parametrize("name", sorted(_header_constants()))
def test_kernel_constant_equals_the_facts_sheet(name):
    value = _header_constants()[name]
    assert name in PINNED, f"LSD_{name} in {HEADER.name} is not in tests/lsd_facts_table.py"
    table = PINNED[name]
    where = f"LSD_{name} = {value!r} in {HEADER.name}, facts sheet {FACT.get(name, ('', ''))[1]}: {table!r}"
    if isinstance(value, int):
        assert isinstance(table, int) and value == table, where
    else:
        assert isinstance(table, float) and np.float32(value) == np.float32(table), where


@pytest.mark.parametrize("name", sorted(_header_constants()))
def test_kernel_constant_equals_host_constant(name):
    value = _header_constants()[name]
    assert hasattr(constants, name), f"lsdflow.constants has no {name} (kernel has LSD_{name})"
    host_value = getattr(constants, name)
    where = f"LSD_{name} = {value!r} in {HEADER.name}, lsdflow.constants.{name} = {host_value!r}"
    if isinstance(value, int):
        assert isinstance(host_value, int) and host_value == value, where
    else:
        assert np.float32(host_value) == np.float32(value), where


# ------------------------------------------------- LSD-SLAM values outside constants.py ----
def _resolve(where: str):
    """The value ``where`` names (see lsd_facts_table.ELSEWHERE)."""
    place, name = where.split(":")
    if place.endswith((".cl", ".h")):
        source = (kernel_dir() / place.removeprefix("kernels/")).read_text()
        defines = dict(re.findall(r"^#define (\w+)[ \t]+(\S+)", source, re.MULTILINE))
        assert name in defines, f"{place} has no #define {name}"
        text = defines[name]
        assert _FLOAT.fullmatch(text), f"{place}: {name} = {text!r} is not a float literal"
        return float(text[:-1])
    value = importlib.import_module(place)
    for part in re.findall(r"\.?(\w+)|\[(\d+)\]", "." + name):
        attr, index = part
        value = value[int(index)] if index else getattr(value, attr)
    return value


@pytest.mark.parametrize("where, table, section, tol", ELSEWHERE, ids=[r[0] for r in ELSEWHERE])
def test_lsd_slam_value_outside_constants_py_equals_the_facts_sheet(where, table, section, tol):
    value = _resolve(where)
    msg = f"{where} = {value!r}, facts sheet {section}: {table!r}"
    if tol:
        assert abs(value - table) <= tol, msg
    else:
        assert _same(value, table), msg


# ----------------------------------------------------------- the checks can fail ----
@pytest.mark.parametrize("host, table, same", [
    (0.075 ** 2, 0.005625, True),        # 1 ulp apart in float64: the same constant
    (0.0056, 0.005625, False),
    (5, 5.0, False),                     # an int where the sheet has a float
    (5.0, 5, False),
    (True, 1, False),
    ((5, 20, 50, 100, 0), (5, 20, 50, 100, 100), False),
    ((5, 20, 50, 100, 0), (5, 20, 50, 100, 0), True),
    (1.01, 1.0100001, False),            # differs in float64 beyond rounding
])
def test_comparison_rejects_near_misses(host, table, same):
    assert _same(host, table) is same


# ------------------------------------------------------- no LSD-SLAM literal inline in kernels ----
#: Literals of LSD-SLAM values distinctive enough that, in a kernel's code, they can only be that
#: value: each must come from kernels/common/lsd_constants.h (pinned above), not be typed inline.
#: (Common numbers such as 0.5f, 2.0f, 3.0f, 4.0f, 5.0f are formula structure and not listed.)
_INLINE_LSD_LITERALS = ("20.0f", "0.7f", "1.4f", "0.001f", "10000.0f", "255.0f", "2.1f", "3.1f",
                        "1300.0f", "1600.0f", "0.005625f", "1.01f", "1.1f", "0.125f", "250.0f",
                        "0.09f", "30.0f", "0.0001f", "1e-10f")


def _code_without_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.DOTALL)
    return re.sub(r"//[^\n]*", " ", text)


def test_kernels_take_lsd_slam_values_from_the_constants_header():
    found = []
    for path in sorted(kernel_dir().rglob("*")):
        if path.suffix not in (".cl", ".h") or path == HEADER:
            continue
        code = _code_without_comments(path.read_text())
        for lit in _INLINE_LSD_LITERALS:
            if re.search(rf"(?<![\w.]){re.escape(lit)}(?!\w)", code):
                found.append(f"{path.relative_to(kernel_dir())}: {lit}")
    assert not found, ("LSD-SLAM values typed inline (use an LSD_* define of lsd_constants.h, "
                       f"pinned by tests/lsd_facts_table.py): {found}")
