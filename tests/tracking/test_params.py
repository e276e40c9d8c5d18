"""The tracking parameter table: Python (host/tracking/params.py) and kernel header
(kernels/tracking/params.h) agree, bad values are refused on both sides, and tuning files are
validated by lsdflow.params.load_tuning.
"""
from __future__ import annotations

import json
import re

import pytest

from lsdflow.resources import kernel_dir
from lsdflow.errors import InputError, ParamError
from lsdflow.params import find_tuning, load_tuning, save_tuning
from lsdflow.tracking.params import TRACKING_PARAMS
from params_header import ParamsHeader, assert_same_choices, assert_same_defaults, assert_same_names

KERNEL_DIR = kernel_dir()

HEADER = KERNEL_DIR / "tracking" / "params.h"


HDR = ParamsHeader(HEADER, "TRACK_")


def test_header_and_table_name_the_same_defines():
    assert_same_names(HDR, TRACKING_PARAMS)


def test_header_defaults_equal_the_table_defaults():
    assert_same_defaults(HDR, TRACKING_PARAMS)


def test_header_checks_allow_exactly_the_table_choices():
    assert_same_choices(HDR, TRACKING_PARAMS)


def test_header_checks_the_banks_unroll_constraint():
    conditions = [c.strip() for c, _ in HDR.checks()]
    assert "TRACK_BANKS % TRACK_UNROLL != 0" in conditions


def test_defaults_resolve_to_the_documented_values():
    values = TRACKING_PARAMS.resolve({})
    assert values == {"TRACK_BANKS": 16, "TRACK_UNROLL": 16, "TRACK_FIXED_POINT": 1,
                      "TRACK_CU": 2, "TRACK_GATHER": 0, "TRACK_VARIANT": "dataflow"}
    assert "TRACK_VARIANT" not in TRACKING_PARAMS.defines(values)  # a host choice, no -D


@pytest.mark.parametrize("name, value", [("TRACK_BANKS", 3), ("TRACK_BANKS", 128),
                                         ("TRACK_UNROLL", 3), ("TRACK_FIXED_POINT", 2),
                                         ("TRACK_CU", 0), ("TRACK_CU", 9),
                                         ("TRACK_VARIANT", "pipelined")])
def test_bad_value_names_the_parameter_and_its_allowed_values(name, value):
    p = TRACKING_PARAMS.params[name]
    with pytest.raises(ParamError) as err:
        TRACKING_PARAMS.resolve({name: value})
    message = str(err.value)
    assert name in message and repr(value) in message
    assert ", ".join(map(str, p.choices)) in message


def test_unknown_parameter_is_named():
    with pytest.raises(ParamError, match="TRACK_BANKZ"):
        TRACKING_PARAMS.resolve({"TRACK_BANKZ": 16})


@pytest.mark.parametrize("banks, unroll", [(4, 16), (8, 16), (2, 4), (1, 2)])
def test_banks_must_be_a_multiple_of_unroll(banks, unroll):
    with pytest.raises(ParamError, match="multiple of TRACK_UNROLL") as err:
        TRACKING_PARAMS.resolve({"TRACK_BANKS": banks, "TRACK_UNROLL": unroll})
    assert f"({banks})" in str(err.value) and f"({unroll})" in str(err.value)


@pytest.mark.parametrize("banks, unroll", [(16, 16), (32, 16), (4, 1), (8, 4)])
def test_banks_that_are_multiples_of_unroll_are_accepted(banks, unroll):
    values = TRACKING_PARAMS.resolve({"TRACK_BANKS": banks, "TRACK_UNROLL": unroll})
    assert (values["TRACK_BANKS"], values["TRACK_UNROLL"]) == (banks, unroll)


@pytest.mark.parametrize("defines, message", [
    ({"TRACK_BANKS": 3, "TRACK_UNROLL": 1}, "TRACK_BANKS must be 1, 2, 4, 8, 16, 32 or 64"),
    ({"TRACK_BANKS": 4, "TRACK_UNROLL": 16}, "TRACK_BANKS must be a multiple of TRACK_UNROLL"),
    ({"TRACK_UNROLL": 3}, "TRACK_UNROLL must be 1, 2, 4, 8 or 16"),
    ({"TRACK_FIXED_POINT": 2}, "TRACK_FIXED_POINT must be 0 or 1"),
    ({"TRACK_CU": 9}, "TRACK_CU must be in 1..8"),
], ids=["banks-3", "banks-4-unroll-16", "unroll-3", "fixed-point-2", "cu-9"])
def test_bad_define_stops_the_kernel_build_with_its_error(runtime, defines, message):
    """Runtime.program passes the defines unchecked: the header's #error must stop the build."""
    assert message in [m for _, m in HDR.checks()]
    for source in ("tracking/pipeline.cl", "tracking/fused.cl"):
        with pytest.raises(RuntimeError) as err:
            runtime.program(source, defines)
        assert message in str(err.value) and source in str(err.value)


# ---------------------------------------------------------------------------- tuning files --
def _tuning(**overrides) -> dict:
    doc = {"format": "lsdflow-tuning", "version": 1, "pipeline": "tracking",
           "device": "Portable Computing Language / test",
           "params": {"TRACK_BANKS": 32, "TRACK_UNROLL": 8, "TRACK_FIXED_POINT": 0,
                      "TRACK_CU": 4, "TRACK_GATHER": 1, "TRACK_VARIANT": "fused"},
           "measured": {"track_ms_median": 1.25}}
    doc.update(overrides)
    return doc


def _write(tmp_path, doc, name="tuning.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc, indent=2))
    return path


def test_load_tuning_reads_a_valid_file(tmp_path):
    values = load_tuning(_write(tmp_path, _tuning()), TRACKING_PARAMS)
    assert values == _tuning()["params"]


def test_load_tuning_fills_defaults_for_parameters_not_in_the_file(tmp_path):
    values = load_tuning(_write(tmp_path, _tuning(params={"TRACK_CU": 1})), TRACKING_PARAMS)
    assert values == {**TRACKING_PARAMS.defaults(), "TRACK_CU": 1}


def test_save_then_load_tuning_round_trips(tmp_path):
    path = tmp_path / "sub" / "best.json"
    save_tuning(path, TRACKING_PARAMS, _tuning()["params"], device="test", measured={"ms": 2.0})
    assert load_tuning(path, TRACKING_PARAMS) == _tuning()["params"]


def test_load_tuning_rejects_another_pipeline(tmp_path):
    path = _write(tmp_path, _tuning(pipeline="mapping"))
    with pytest.raises(ParamError, match="'pipeline'") as err:
        load_tuning(path, TRACKING_PARAMS)
    assert str(path) in str(err.value) and "mapping" in str(err.value)


def test_load_tuning_rejects_an_unknown_parameter(tmp_path):
    path = _write(tmp_path, _tuning(params={"TRACK_WIDTH": 4}))
    with pytest.raises(ParamError, match="TRACK_WIDTH") as err:
        load_tuning(path, TRACKING_PARAMS)
    assert str(path) in str(err.value)


def test_load_tuning_rejects_an_out_of_range_value(tmp_path):
    path = _write(tmp_path, _tuning(params={"TRACK_UNROLL": 32, "TRACK_BANKS": 32}))
    with pytest.raises(ParamError, match="TRACK_UNROLL = 32 is not allowed") as err:
        load_tuning(path, TRACKING_PARAMS)
    assert str(path) in str(err.value) and "1, 2, 4, 8, 16" in str(err.value)


def test_load_tuning_rejects_a_broken_constraint(tmp_path):
    path = _write(tmp_path, _tuning(params={"TRACK_UNROLL": 16, "TRACK_BANKS": 8}))
    with pytest.raises(ParamError, match="multiple of TRACK_UNROLL") as err:
        load_tuning(path, TRACKING_PARAMS)
    assert str(path) in str(err.value)


def test_load_tuning_reports_the_line_of_malformed_json(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{\n  "format": "lsdflow-tuning",\n  "version": 1,,\n  "pipeline": "tracking"\n}\n')
    with pytest.raises(ParamError, match="line 3") as err:
        load_tuning(path, TRACKING_PARAMS)
    assert str(path) in str(err.value)


def test_load_tuning_of_a_missing_file_is_an_input_error(tmp_path):
    path = tmp_path / "absent.json"
    with pytest.raises(InputError, match="absent.json"):
        load_tuning(path, TRACKING_PARAMS)


def _device_file(tmp_path, name, device, default=False):
    return _write(tmp_path, {**_tuning(), "device": device, "default": default}, name)


def test_find_tuning_prefers_the_most_specific_device(tmp_path):
    """A file measured on one CPU beats the driver's general file, whatever their order."""
    general = _device_file(tmp_path, "a-general.json", "Portable Computing Language / pthread",
                           default=True)
    epyc = _device_file(tmp_path, "z-epyc.json", "Portable Computing Language / pthread-AMD EPYC")
    _device_file(tmp_path, "basic.json", "Portable Computing Language / basic")
    name = "Portable Computing Language / pthread-AMD EPYC 7763 64-Core Processor"
    assert find_tuning(TRACKING_PARAMS, tmp_path, name) == epyc
    assert find_tuning(TRACKING_PARAMS, tmp_path, "portable computing language / pthread-Intel(R) "
                       "Xeon(R)") == general
    assert find_tuning(TRACKING_PARAMS, tmp_path, "NVIDIA CUDA / NVIDIA H100") is None


def test_every_project_tuning_file_is_valid_for_its_table():
    """The files in tuning/ are data the launchers read back: each one loads against its table."""
    from lsdflow.mapping.params import MAPPING_PARAMS
    from lsdflow.resources import tuning_dir

    TUNING_DIR = tuning_dir()

    tables = {"tracking": TRACKING_PARAMS, "mapping": MAPPING_PARAMS}
    files = sorted(TUNING_DIR.glob("*.json"))
    assert files
    for f in files:
        doc = json.loads(f.read_text())
        load_tuning(f, tables[doc["pipeline"]])
