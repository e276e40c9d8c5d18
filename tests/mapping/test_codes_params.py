"""The mapping core's host mirrors agree with its kernel headers and kernel signatures.

* host/mapping/codes.py == the #defines of kernels/mapping/common.h (every MAP_ACT_*,
  MAP_CODE_*, MAP_OP_*, MAP_STAT_*, MAP_FSTAT_*) and MAP_MAX_STEPS / MAP_MAX_SAMPLES of
  kernels/mapping/params.h, in both directions;
* host/mapping/params.py's table == kernels/mapping/params.h (defaults, allowed values, the head
  comment's table); bad values raise ParamError; a bad define stops the kernel build with the
  header's #error text;
* host/mapping/graph.py CHANNELS == the CHANNEL(...) lines of kernels/mapping/channels.h (names,
  element structs, depths, order), and every stage kernel's ordinary arguments, CH_IN and CH_OUT
  lists (parsed from its .cl signature) equal its launcher's ``args``, ``inputs``, ``outputs``
  and the graph's producer / consumer / element struct of each channel.
"""
from __future__ import annotations

import re

import pytest

from lsdflow.resources import kernel_dir
from lsdflow.errors import ParamError
from lsdflow.mapping import codes
from lsdflow.mapping.check import MapCheck
from lsdflow.mapping.depth import MapDepth
from lsdflow.mapping.epipolar import MapEpipolar
from lsdflow.mapping.fetch import MapFetch
from lsdflow.mapping.fill import MapFill
from lsdflow.mapping.fused import MapFused
from lsdflow.mapping.generate import MapGenerate
from lsdflow.mapping.graph import CHANNELS, STAGES
from lsdflow.mapping.integrate import MapIntegrate
from lsdflow.mapping.lpu import MapLpu
from lsdflow.mapping.pack import MapPack
from lsdflow.mapping.params import MAPPING_PARAMS
from params_header import ParamsHeader, assert_same_choices, assert_same_defaults, assert_same_names
from lsdflow.mapping.regularize import MapRegularize
from lsdflow.mapping.subpixel import MapSubpixel
from lsdflow.mapping.unpack import MapUnpack

KERNEL_DIR = kernel_dir()

MAPPING = KERNEL_DIR / "mapping"
LAUNCHERS = [MapUnpack, MapCheck, MapEpipolar, MapGenerate, MapFetch, MapSubpixel, MapLpu,
             MapDepth, MapIntegrate, MapFill, MapRegularize, MapPack]

#: header outcome names whose codes.OP_NAMES spelling differs (documented alias)
OP_ALIASES = {"INVALIDATED": "invalidated_grad"}
#: op-code flags and counts: header name -> codes.py attribute
OP_EXTRAS = {"OUTCOMES": "OP_OUTCOMES", "OUTCOME_MASK": "OP_OUTCOME_MASK", "FILLED": "OP_FILLED",
             "REG_REMOVED": "OP_REG_REMOVED", "OCCLUDED": "OP_OCCLUDED"}


def _text(path) -> str:
    return path.read_text().replace("\\\n", " ")  # join continued preprocessor lines


def _strip_comments(text: str) -> str:
    return re.sub(r"//[^\n]*", "", re.sub(r"/\*.*?\*/", "", text, flags=re.S))


# ---------------------------------------------------------------------------------- codes ----
def header_constants() -> dict[str, int]:
    """Every ``#define MAP_NAME <integer expression>`` of common.h and params.h, evaluated
    (expressions may use earlier MAP_ names)."""
    values: dict[str, int] = {}
    for header in ("params.h", "common.h"):
        body = _strip_comments(_text(MAPPING / header))
        for name, expr in re.findall(r"^#define (MAP_\w+)[ \t]+([^\n]+)$", body, flags=re.M):
            expr = expr.strip()
            if not re.fullmatch(r"[\w\s()+\-*]+", expr):
                continue
            env = dict(values)
            try:
                values[name] = int(eval(expr, {"__builtins__": {}}, env))  # noqa: S307
            except NameError:
                continue  # refers to a parameter define (e.g. MAP_FU = MAP_FAST_UNROLL)
    return values


def _codes_attribute(name: str) -> str | None:
    """The codes.py attribute a header MAP_ name mirrors (None: outcome op-codes, see OP)."""
    short = name[len("MAP_"):]
    for prefix in ("ACT_", "CODE_", "STAT_", "FSTAT_"):
        if short.startswith(prefix):
            return short
    if short in ("STATS", "FSTATS"):
        return short
    if short in ("MAX_STEPS", "MAX_SAMPLES"):
        return short
    if short.startswith("OP_"):
        return OP_EXTRAS.get(short[3:])
    raise AssertionError(f"{name}: no rule for its codes.py counterpart")


MIRRORED_PREFIXES = ("MAP_ACT_", "MAP_CODE_", "MAP_OP_", "MAP_STAT", "MAP_FSTAT")


def _mirrored_header() -> dict[str, int]:
    h = header_constants()
    out = {k: v for k, v in h.items() if k.startswith(MIRRORED_PREFIXES)}
    out["MAP_MAX_STEPS"] = h["MAP_MAX_STEPS"]
    out["MAP_MAX_SAMPLES"] = h["MAP_MAX_SAMPLES"]
    return out


def test_header_constants_are_all_found():
    h = _mirrored_header()
    assert len([k for k in h if k.startswith("MAP_ACT_")]) == 8
    assert len([k for k in h if k.startswith("MAP_CODE_")]) == 8
    assert len([k for k in h if k.startswith("MAP_STAT_")]) == 7
    assert len([k for k in h if k.startswith("MAP_OP_")]) == codes.OP_OUTCOMES + len(OP_EXTRAS)
    assert len([k for k in h if k.startswith("MAP_FSTAT_")]) == 2
    assert h["MAP_STATS"] == h["MAP_STAT_STEPS"] + h["MAP_MAX_STEPS"] + 1
    assert h["MAP_MAX_SAMPLES"] == h["MAP_MAX_STEPS"] + 4


def test_every_header_code_equals_its_python_mirror():
    for name, value in _mirrored_header().items():
        attr = _codes_attribute(name)
        if attr is None:
            continue
        assert hasattr(codes, attr), f"{name} has no mirror codes.{attr}"
        assert getattr(codes, attr) == value, \
            f"codes.{attr} = {getattr(codes, attr)}, {name} = {value}"


def test_outcome_op_codes_equal_the_python_names_and_numbers():
    h = _mirrored_header()
    outcomes = {k[len("MAP_OP_"):]: v for k, v in h.items()
                if k.startswith("MAP_OP_") and k[len("MAP_OP_"):] not in OP_EXTRAS}
    assert sorted(outcomes.values()) == list(range(codes.OP_OUTCOMES)), \
        "the outcome codes are 0 .. OP_OUTCOMES - 1, once each"
    for short, value in outcomes.items():
        name = OP_ALIASES.get(short, short.lower())
        assert codes.OP_NAMES[value] == name, \
            f"MAP_OP_{short} = {value}: codes.OP_NAMES[{value}] is {codes.OP_NAMES[value]!r}"
        assert codes.OP[name] == value


def test_every_python_code_has_a_header_define():
    """The reverse direction: no constant of codes.py lacks its #define."""
    h = _mirrored_header()
    mirrored = {_codes_attribute(n) for n in h} - {None}
    python = {n for n, v in vars(codes).items() if n.isupper() and isinstance(v, int)}
    assert python == mirrored, f"only in codes.py: {sorted(python - mirrored)}, only in the " \
                               f"headers: {sorted(mirrored - python)}"


def test_op_flags_do_not_overlap_the_outcome_bits():
    for flag in (codes.OP_FILLED, codes.OP_REG_REMOVED, codes.OP_OCCLUDED):
        assert flag & codes.OP_OUTCOME_MASK == 0 and flag & (flag - 1) == 0, flag
    assert codes.OP_OUTCOMES - 1 <= codes.OP_OUTCOME_MASK


# --------------------------------------------------------------------------------- params ----
PARAMS_H = MAPPING / "params.h"


HDR = ParamsHeader(PARAMS_H, "MAP_")


def test_header_and_table_name_the_same_defines():
    assert_same_names(HDR, MAPPING_PARAMS)


def test_header_defaults_equal_the_table_defaults():
    assert_same_defaults(HDR, MAPPING_PARAMS)


def test_header_checks_allow_exactly_the_table_choices():
    assert_same_choices(HDR, MAPPING_PARAMS)


def test_defaults_resolve_to_the_documented_values():
    values = MAPPING_PARAMS.resolve({})
    assert values == {"MAP_UNROLL": 8, "MAP_FAST_UNROLL": 8, "MAP_FIXED_POINT": 0, "MAP_CU": 2,
                      "MAP_MAX_WIDTH": 640, "MAP_GATHER": 0, "MAP_VARIANT": "dataflow"}
    assert "MAP_VARIANT" not in MAPPING_PARAMS.defines(values)  # a host choice, no -D


@pytest.mark.parametrize("name, value", [
    ("MAP_UNROLL", 3), ("MAP_UNROLL", 32), ("MAP_FAST_UNROLL", 0), ("MAP_FIXED_POINT", 2),
    ("MAP_CU", 0), ("MAP_CU", 9), ("MAP_MAX_WIDTH", 100), ("MAP_MAX_WIDTH", 2064),
    ("MAP_MAX_WIDTH", 48), ("MAP_VARIANT", "pipelined"), ("MAP_UNROLL", "eight")])
def test_bad_value_names_the_parameter_and_its_allowed_values(name, value):
    p = MAPPING_PARAMS.params[name]
    with pytest.raises(ParamError) as err:
        MAPPING_PARAMS.resolve({name: value})
    message = str(err.value)
    assert name in message and repr(value) in message
    assert ", ".join(map(str, p.choices)) in message


def test_string_values_of_allowed_numbers_are_accepted():
    values = MAPPING_PARAMS.resolve({"MAP_UNROLL": "16", "MAP_MAX_WIDTH": "1280"})
    assert values["MAP_UNROLL"] == 16 and values["MAP_MAX_WIDTH"] == 1280


def test_unknown_parameter_is_named():
    with pytest.raises(ParamError, match="MAP_UNROL'") as err:
        MAPPING_PARAMS.resolve({"MAP_UNROL": 8})
    assert "MAP_UNROLL" in str(err.value)  # the known names are listed


@pytest.mark.parametrize("defines, message", [
    ({"MAP_UNROLL": 3}, "MAP_UNROLL must be 1, 2, 4, 8 or 16"),
    ({"MAP_FAST_UNROLL": 32}, "MAP_FAST_UNROLL must be 1, 2, 4, 8 or 16"),
    ({"MAP_FIXED_POINT": 2}, "MAP_FIXED_POINT must be 0 or 1"),
    ({"MAP_CU": 9}, "MAP_CU must be in 1..8"),
    ({"MAP_MAX_WIDTH": 100}, "MAP_MAX_WIDTH must be a multiple of 16 in 64..2048"),
], ids=["unroll-3", "fast-unroll-32", "fixed-point-2", "cu-9", "max-width-100"])
def test_bad_define_stops_the_kernel_build_with_its_error(runtime, defines, message):
    """Runtime.program passes defines unchecked: the header's #error must stop every program."""
    assert message in [m for _, m in HDR.checks()]
    for source in ("mapping/pipeline.cl", "mapping/fused.cl", "mapping/lifecycle.cl"):
        with pytest.raises(RuntimeError) as err:
            runtime.program(source, defines)
        assert message in str(err.value) and source in str(err.value)


def test_stage_files_each_include_the_parameter_checks():
    """Each stage file is a complete program (design 0): it includes mapping/channels.h, which
    includes params.h, so a stage built alone is checked too."""
    assert '#include "mapping/params.h"' in (MAPPING / "channels.h").read_text()
    for launcher in LAUNCHERS:
        text = (MAPPING / f"{launcher.kernel_name[len('map_'):]}.cl").read_text()
        assert '#include "mapping/channels.h"' in text, launcher.kernel_name


# ------------------------------------------------------------------------------- channels ----
def header_channels() -> list[tuple[str, str, int]]:
    body = _strip_comments((MAPPING / "channels.h").read_text())
    return [(n, t, int(d)) for n, t, d in
            re.findall(r"^CHANNEL\((\w+),\s*(\w+),\s*(\d+)\)", body, flags=re.M)]


def kernel_signature(stage_file: str, kernel: str) -> tuple[list[str], list[tuple], list[tuple]]:
    """(ordinary argument names, CH_IN (name, type) list, CH_OUT list) of ``kernel``."""
    text = _strip_comments((MAPPING / stage_file).read_text())
    m = re.search(r"STAGE_KERNEL\s+void\s+" + kernel + r"\s*\(", text)
    assert m, f"{stage_file}: no STAGE_KERNEL {kernel}"
    depth, i = 1, m.end()
    while depth:
        depth += {"(": 1, ")": -1}.get(text[i], 0)
        i += 1
    params = text[m.end():i - 1]
    channels = re.findall(r"CH_(IN|OUT)\((\w+),\s*(\w+)\)", params)
    first = re.search(r"CH_(IN|OUT)\(", params)
    ordinary = params[:first.start()] if first else params
    names = [re.findall(r"\w+", a)[-1] for a in ordinary.split(",") if a.strip()]
    # every CH_IN precedes every CH_OUT
    kinds = [k for k, _, _ in channels]
    assert kinds == sorted(kinds), f"{kernel}: CH_IN after CH_OUT"
    ins = [(n, t) for k, n, t in channels if k == "IN"]
    outs = [(n, t) for k, n, t in channels if k == "OUT"]
    return names, ins, outs


def test_graph_channels_equal_the_header_lines():
    graph = [(n, e, d) for n, _, _, e, d in CHANNELS]
    assert graph == header_channels()


def test_every_channel_joins_two_pipeline_stages():
    for name, producer, consumer, _, _ in CHANNELS:
        assert producer in STAGES and consumer in STAGES, name
        assert STAGES.index(producer) < STAGES.index(consumer), f"{name} runs backwards"
    assert STAGES == [launcher.kernel_name for launcher in LAUNCHERS]


@pytest.mark.parametrize("launcher", LAUNCHERS, ids=lambda l: l.kernel_name)
def test_kernel_signature_equals_the_launcher_and_graph(launcher):
    stage_file = f"{launcher.kernel_name[len('map_'):]}.cl"
    names, ins, outs = kernel_signature(stage_file, launcher.kernel_name)
    assert tuple(names) == launcher.args, f"{launcher.kernel_name}: arguments {names}"
    assert tuple(n for n, _ in ins) == launcher.inputs
    assert tuple(n for n, _ in outs) == launcher.outputs
    assert names[:2] == ["u", "bands"], "every stage takes the update and the bands first"
    graph = {n: (p, c, e) for n, p, c, e, _ in CHANNELS}
    for n, t in ins:
        assert graph[n][1] == launcher.kernel_name and graph[n][2] == t, f"{n}: {graph[n]}"
    for n, t in outs:
        assert graph[n][0] == launcher.kernel_name and graph[n][2] == t, f"{n}: {graph[n]}"


def test_every_graph_channel_is_used_by_exactly_its_two_kernels():
    used: dict[str, list[str]] = {}
    for launcher in LAUNCHERS:
        _, ins, outs = kernel_signature(f"{launcher.kernel_name[len('map_'):]}.cl",
                                        launcher.kernel_name)
        for n, _ in ins + outs:
            used.setdefault(n, []).append(launcher.kernel_name)
    for name, producer, consumer, _, _ in CHANNELS:
        assert sorted(used.pop(name)) == sorted([producer, consumer]), name
    assert not used, f"channels in kernels but not in the graph: {sorted(used)}"


def test_fused_kernel_arguments_equal_its_launcher():
    names, ins, outs = kernel_signature("fused.cl", "map_fused")
    assert tuple(names) == MapFused.args and not ins and not outs
