"""The Sim(3) parameter table: Python (host/sim3/params.py) and kernel header
(kernels/sim3/params.h) agree, and bad values are refused on both sides."""
from __future__ import annotations

import pytest

from lsdflow.errors import ParamError
from lsdflow.resources import kernel_dir
from lsdflow.sim3.params import SIM3_PARAMS
from params_header import ParamsHeader, assert_same_choices, assert_same_defaults, assert_same_names

HDR = ParamsHeader(kernel_dir() / "sim3" / "params.h", "SIM3_")


def test_header_and_table_agree_on_names_defaults_and_choices():
    assert_same_names(HDR, SIM3_PARAMS)
    assert_same_defaults(HDR, SIM3_PARAMS)
    assert_same_choices(HDR, SIM3_PARAMS)
    assert "SIM3_BANKS % SIM3_UNROLL != 0" in [c.strip() for c, _ in HDR.checks()]


def test_defaults_resolve_to_the_documented_values():
    values = SIM3_PARAMS.resolve({})
    assert values == {"SIM3_BANKS": 16, "SIM3_UNROLL": 16, "SIM3_FIXED_POINT": 1, "SIM3_CU": 2,
                      "SIM3_GATHER": 0, "SIM3_VARIANT": "dataflow"}
    assert "SIM3_VARIANT" not in SIM3_PARAMS.defines(values)


@pytest.mark.parametrize("values, match", [
    ({"SIM3_BANKS": 3}, "SIM3_BANKS = 3 is not allowed"),
    ({"SIM3_CU": 9}, "SIM3_CU = 9 is not allowed"),
    ({"SIM3_VARIANT": "pipelined"}, "SIM3_VARIANT = 'pipelined'"),
    ({"SIM3_BANKS": 8, "SIM3_UNROLL": 16}, r"SIM3_BANKS \(8\) must be a multiple of SIM3_UNROLL"),
    ({"TRACK_BANKS": 16}, "unknown sim3 parameter 'TRACK_BANKS'"),
])
def test_bad_values_are_refused_by_the_table(values, match):
    with pytest.raises(ParamError, match=match):
        SIM3_PARAMS.resolve(values)


@pytest.mark.parametrize("defines, message", [
    ({"SIM3_BANKS": 3, "SIM3_UNROLL": 1}, "SIM3_BANKS must be 1, 2, 4, 8, 16, 32 or 64"),
    ({"SIM3_BANKS": 4, "SIM3_UNROLL": 16}, "SIM3_BANKS must be a multiple of SIM3_UNROLL"),
    ({"SIM3_GATHER": 2}, "SIM3_GATHER must be 0 or 1"),
    ({"TRACK_UNROLL": 4}, "a Sim(3) program takes SIM3_* parameters only"),
], ids=["banks-3", "banks-4-unroll-16", "gather-2", "track-define"])
def test_bad_define_stops_the_kernel_build_with_its_error(runtime, defines, message):
    assert any(message in m for _, m in HDR.checks())
    for source in ("sim3/pipeline.cl", "sim3/fused.cl"):
        with pytest.raises(RuntimeError) as err:
            runtime.program(source, defines)
        assert message in str(err.value)
