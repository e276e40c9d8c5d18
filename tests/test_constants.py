"""kernels/common/lsd_constants.h and host/constants.py hold the same LSD-SLAM constants.

A float define (``1.5f``) is what the kernels compute with, so it must equal the host value
rounded to float32 (``0.075 ** 2`` on the host is 0.005625 in float32 like ``0.005625f``); an
integer define (``5``, ``(-1)``) must equal an integer host constant exactly.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from lsdflow import KERNEL_DIR, constants

HEADER = KERNEL_DIR / "common" / "lsd_constants.h"
_DEFINE = re.compile(r"^#define LSD_(\w+)[ \t]+(\S+)", re.MULTILINE)
_FLOAT = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?f")
_INT = re.compile(r"\(?([-+]?\d+)\)?")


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


def test_header_defines_the_tracking_constants():
    assert {"MAX_DIFF_CONSTANT", "MAX_DIFF_GRAD_MULT", "CAMERA_PIXEL_NOISE2", "VAR_WEIGHT",
            "HUBER_D_SE3"} <= set(_header_constants())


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
