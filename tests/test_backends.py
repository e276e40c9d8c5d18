"""Every kernel program parses for the Intel and Xilinx FPGA backends, without an FPGA toolchain.

PoCL can only build the emulated backend (shared/reference/opencl-on-pocl.md), so the vendor
backends of kernels/common/channels.h are checked with upstream clang through PyPI's ``libclang``
(``clang.cindex``). The parse is ``-x cl -cl-std=CL2.0 -cl-no-stdinc -I kernels`` plus a test-only
vendor header (tests/vendor/intel_channels.h or xilinx_pipes.h, each including
tests/vendor/opencl_builtins.h; compiled once per backend into a precompiled header, the same as
``-include``) and ``-DLSD_BACKEND=1`` (intel) or ``=2`` (xilinx). The vendor headers are shims: they
make the vendor primitives type-checked functions of plain OpenCL 2.0, so a parse proves that the
macro layer expands, that every stage body is valid C with the vendor primitives where the vendor
expects them, and that no stage needs a vendor #ifdef.

Conventions the discovery relies on (no edits needed when a pipeline is added):

* every ``kernels/**/*.cl`` is a complete program (fragments meant only for inclusion are ``.h``);
* the pipeline of ``kernels/<p>/...`` is ``<p>``; when ``host/<p>/params.py`` holds a
  :class:`~lsdflow.params.ParamTable`, each program is parsed with the table's defaults and, one
  parameter at a time, with the smallest and the largest allowed value of every define
  (combinations the table itself rejects are left out). The xilinx backend requires one compute
  unit in the source (Vitis replicates them at link time), so there every ``*_CU`` define is 1.
  A program without a table is parsed with its headers' defaults.

Skips cleanly when libclang is not importable.
"""
from __future__ import annotations

import importlib.util
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from lsdflow.resources import kernel_dir
from lsdflow.errors import ParamError
from lsdflow.opencl import _format_define
from lsdflow.params import ParamTable

VENDOR_DIR = Path(__file__).resolve().parent / "vendor"
KERNEL_DIR = kernel_dir()
BASE_ARGS = ["-x", "cl", "-cl-std=CL2.0", "-cl-no-stdinc"]
FOR_SERIALIZATION = 0x10  #: CXTranslationUnit_ForSerialization (not named in clang.cindex)


@dataclass(frozen=True)
class Backend:
    name: str
    value: int  #: LSD_BACKEND
    header: str  #: the shim in tests/vendor/
    read: str  #: the vendor call CH_READ must become
    write: str  #: the vendor call CH_WRITE must become
    annotation: str  #: the shim's mark on a declared channel variable
    channel_array: bool  #: channels are arrays indexed by the compute unit (intel)
    attributes: frozenset  #: vendor attributes (upstream clang warns "unknown attribute")


BACKENDS = {
    "intel": Backend("intel", 1, "intel_channels.h", "read_channel_intel", "write_channel_intel",
                     "lsd_intel_channel", True,
                     frozenset({"depth", "max_global_work_dim", "num_compute_units", "register",
                                "autorun", "max_work_group_size", "uses_global_work_offset",
                                "numbanks", "bankwidth", "singlepump", "doublepump", "memory",
                                "bank_bits", "max_replicates", "simple_dual_port", "merge",
                                "num_simd_work_items", "io"})),
    "xilinx": Backend("xilinx", 2, "xilinx_pipes.h", "read_pipe_block", "write_pipe_block",
                      "lsd_xilinx_pipe", False,
                      frozenset({"xcl_reqd_pipe_depth", "xcl_pipeline_loop", "xcl_array_partition",
                                 "xcl_array_reshape", "xcl_dataflow", "xcl_pipeline_workitems",
                                 "xcl_max_work_group_size", "xcl_zero_global_work_offset",
                                 "xcl_loop_tripcount"})),
}


# ------------------------------------------------------------------------------ discovery ---
def kernel_programs() -> list[str]:
    """Every .cl file under kernels/, relative to it."""
    return sorted(p.relative_to(KERNEL_DIR).as_posix() for p in KERNEL_DIR.rglob("*.cl"))


def param_table(program: str) -> ParamTable | None:
    """The ParamTable of the program's pipeline (host/<pipeline>/params.py), if there is one."""
    parts = program.split("/")
    if len(parts) < 2:
        return None
    try:
        if importlib.util.find_spec(f"lsdflow.{parts[0]}.params") is None:
            return None
    except ModuleNotFoundError:  # lsdflow.<name> is a module, not a package
        return None
    module = importlib.import_module(f"lsdflow.{parts[0]}.params")
    tables = [v for v in vars(module).values() if isinstance(v, ParamTable)]
    named = [t for t in tables if t.pipeline == parts[0]]
    return (named or tables or [None])[0]


def define_sets(table: ParamTable | None, backend: str) -> list[dict]:
    """The -D value sets a program is parsed with (module docstring); the defaults come first."""
    if table is None:
        return [{}]
    base = table.defaults()
    candidates = [base] + [{**base, p.name: c} for p in table if p.kind == "define"
                           for c in (p.choices[0], p.choices[-1])]
    out: list[dict] = []
    for values in candidates:
        if backend == "xilinx":
            values = {k: (1 if k.endswith("_CU") else v) for k, v in values.items()}
        try:
            values = table.resolve(values)
        except ParamError:
            continue
        defines = table.defines(values)
        if defines not in out:
            out.append(defines)
    return out


def compute_units(defines: dict) -> int:
    """The compute units a define set asks for (the pipeline's *_CU define; 1 without one)."""
    return next((int(v) for k, v in defines.items() if k.endswith("_CU")), 1)


def _case_id(backend: str, program: str, defines: dict) -> str:
    short = ",".join(f"{k.split('_', 1)[-1]}={v}" for k, v in defines.items())
    return f"{backend}-{program}" + (f"-{short}" if short else "")


def _cases(defaults_only: bool) -> list:
    cases = []
    for program in kernel_programs():
        table = param_table(program)
        for backend in BACKENDS:
            sets = define_sets(table, backend)
            for defines in sets[:1] if defaults_only else sets:
                cases.append(pytest.param(backend, program, defines,
                                          id=_case_id(backend, program, defines)))
    return cases


ALL_CASES = _cases(defaults_only=False)
DEFAULT_CASES = _cases(defaults_only=True)


# -------------------------------------------------------------------------------- parsing ---
class BackendParser:
    """Parses kernel programs with libclang for one backend or the other (TUs cached)."""

    def __init__(self, cindex, workdir: Path):
        self.ci = cindex
        self.index = cindex.Index.create()
        self.prelude = {name: self._prelude(b, workdir) for name, b in BACKENDS.items()}
        self._cache: dict = {}

    def _prelude(self, backend: Backend, workdir: Path) -> list[str]:
        """Arguments that bring in the backend's vendor header: a PCH of it, else -include."""
        header = VENDOR_DIR / backend.header
        tu = self.index.parse(str(header), args=BASE_ARGS,
                              options=self.ci.TranslationUnit.PARSE_INCOMPLETE | FOR_SERIALIZATION)
        broken = [str(d) for d in tu.diagnostics if d.severity >= self.ci.Diagnostic.Error]
        if broken:
            raise AssertionError(f"{header} does not parse:\n" + "\n".join(broken))
        pch = workdir / f"{backend.name}.pch"
        try:
            tu.save(str(pch))
        except self.ci.TranslationUnitSaveError:
            return ["-include", str(header)]
        return ["-include-pch", str(pch)]

    def args(self, backend: str, defines: dict) -> list[str]:
        return (BASE_ARGS + [f"-I{KERNEL_DIR}"] + self.prelude[backend]
                + [f"-DLSD_BACKEND={BACKENDS[backend].value}"]
                + [_format_define(k, v) for k, v in defines.items()])

    def parse(self, backend: str, program: str, defines: dict, source: str | None = None):
        """The translation unit of kernels/<program> (or of ``source`` under that name)."""
        key = (backend, program, tuple(defines.items()), source)
        if key not in self._cache:
            path = str(KERNEL_DIR / program)
            unsaved = [(path, source)] if source is not None else None
            self._cache[key] = self.index.parse(
                path, args=self.args(backend, defines), unsaved_files=unsaved,
                options=self.ci.TranslationUnit.PARSE_DETAILED_PROCESSING_RECORD)
        return self._cache[key]

    def channel_use(self, backend: str, program: str, defines: dict) -> "ChannelUse":
        """channel_use() of the program's TU (cached: walking the AST is the slow part)."""
        key = ("use", backend, program, tuple(defines.items()))
        if key not in self._cache:
            self._cache[key] = channel_use(self.ci, self.parse(backend, program, defines),
                                           BACKENDS[backend])
        return self._cache[key]

    def errors(self, tu) -> list[str]:
        return [str(d) for d in tu.diagnostics if d.severity >= self.ci.Diagnostic.Error]

    def command(self, backend: str, program: str, defines: dict) -> str:
        """The equivalent clang command line (with -include instead of the session's PCH)."""
        args = self.args(backend, defines)
        i = args.index(self.prelude[backend][0])
        args[i:i + 2] = ["-include", str(VENDOR_DIR / BACKENDS[backend].header)]
        return "clang " + " ".join(args) + f" -fsyntax-only {KERNEL_DIR / program}"


@pytest.fixture(scope="module")
def parser(tmp_path_factory) -> BackendParser:
    cindex = pytest.importorskip(
        "clang.cindex", reason="PyPI's libclang (clang.cindex) is not installed: "
                               "`pip install libclang` to check the FPGA backends",
        exc_type=ImportError)
    try:
        cindex.conf.lib  # loads the shared library
    except cindex.LibclangError as exc:
        pytest.skip(f"libclang's shared library cannot be loaded: {exc}")
    return BackendParser(cindex, tmp_path_factory.mktemp("backend_pch"))


KERNEL_PREFIX = f"{KERNEL_DIR}/"  # libclang names the kernel files by -I path: KERNEL_DIR/...


def in_kernels(cursor) -> bool:
    f = cursor.location.file
    return f is not None and f.name.startswith(KERNEL_PREFIX)


@dataclass
class ChannelUse:
    """What the parsed AST of one program shows about its channels."""

    macro_uses: Counter  #: CHANNEL / CH_READ / CH_WRITE expansions in the kernel files
    calls: list  #: (vendor function, channel VAR_DECL or None, indexed by get_compute_id)
    channels: list  #: program-scope VAR_DECLs carrying the shim's channel annotation
    emulated_params: list  #: parameters that only the emulated backend should have


def channel_use(ci, tu, backend: Backend) -> ChannelUse:
    K = ci.CursorKind
    use = ChannelUse(Counter(), [], [], [])
    for top in tu.cursor.get_children():
        if not in_kernels(top):
            continue
        if top.kind == K.MACRO_INSTANTIATION:
            if top.spelling in ("CHANNEL", "CH_READ", "CH_WRITE"):
                use.macro_uses[top.spelling] += 1
            continue
        if top.kind == K.VAR_DECL and any(c.kind == K.ANNOTATE_ATTR
                                          and c.spelling == backend.annotation
                                          for c in top.get_children()):
            use.channels.append(top)
        for c in top.walk_preorder():
            if c.kind == K.PARM_DECL and re.search(r"_(fifo|ctl|slot|cap)$", c.spelling):
                use.emulated_params.append(f"{top.spelling}({c.spelling})")
            elif c.kind == K.CALL_EXPR and c.spelling in (backend.read, backend.write):
                first = next(iter(c.get_arguments()), None)
                nodes = list(first.walk_preorder()) if first is not None else []
                var = next((n.referenced for n in nodes if n.kind == K.DECL_REF_EXPR
                            and n.referenced is not None and n.referenced.kind == K.VAR_DECL), None)
                by_cu = any(n.kind == K.CALL_EXPR and n.spelling == "get_compute_id" for n in nodes)
                use.calls.append((c.spelling, var, by_cu))
    return use


# ---------------------------------------------------------------------------------- tests ---
def test_discovery_finds_the_tracking_programs():
    programs = kernel_programs()
    for p in ("tracking/pipeline.cl", "tracking/fused.cl", "tracking/read.cl",
              "tracking/project.cl", "tracking/interp.cl", "tracking/residual.cl",
              "tracking/accumulate.cl"):
        assert p in programs


def test_define_sets_vary_each_tracking_parameter_and_keep_xilinx_at_one_compute_unit():
    table = param_table("tracking/pipeline.cl")
    assert table is not None
    intel = define_sets(table, "intel")
    xilinx = define_sets(table, "xilinx")
    assert {d["TRACK_UNROLL"] for d in intel} == {1, 16}
    assert {d["TRACK_FIXED_POINT"] for d in intel} == {0, 1}
    assert {1, 2} <= {d["TRACK_CU"] for d in intel}
    assert {d["TRACK_CU"] for d in xilinx} == {1}
    assert {d["TRACK_UNROLL"] for d in xilinx} == {1, 16}


@pytest.mark.parametrize("backend, program, defines", ALL_CASES)
def test_program_parses_without_errors(parser, backend, program, defines):
    tu = parser.parse(backend, program, defines)
    errors = parser.errors(tu)
    assert not errors, (f"{program} does not parse for the {backend} backend\n"
                        f"  {parser.command(backend, program, defines)}\n" + "\n".join(errors))


@pytest.mark.parametrize("backend, program, defines", ALL_CASES)
def test_only_the_backends_own_vendor_attributes_are_unknown_to_clang(parser, backend, program,
                                                                      defines):
    """A misspelt attribute, or one of the other vendor's, would be silently ignored on hardware."""
    tu = parser.parse(backend, program, defines)
    unknown = {}
    for d in tu.diagnostics:
        m = re.match(r"unknown attribute '(\w+)' ignored", d.spelling)
        if m and m.group(1) not in BACKENDS[backend].attributes:
            unknown[m.group(1)] = f"{d.location.file}:{d.location.line}"
    assert not unknown, f"attributes that are not {backend} attributes: {unknown}"


@pytest.mark.parametrize("backend, program, defines", DEFAULT_CASES)
def test_channel_operations_become_the_vendor_primitives(parser, backend, program, defines):
    be = BACKENDS[backend]
    tu = parser.parse(backend, program, defines)
    assert not parser.errors(tu)
    use = parser.channel_use(backend, program, defines)
    calls = Counter(name for name, _v, _c in use.calls)
    assert calls[be.read] == use.macro_uses["CH_READ"]
    assert calls[be.write] == use.macro_uses["CH_WRITE"]
    assert len(use.channels) == use.macro_uses["CHANNEL"]
    assert not use.emulated_params, (f"emulated FIFO arguments under {backend}:"
                                     f" {use.emulated_params}")


@pytest.mark.parametrize("backend, program, defines", DEFAULT_CASES)
def test_every_vendor_call_names_a_declared_program_scope_channel(parser, backend, program,
                                                                   defines):
    be = BACKENDS[backend]
    use = parser.channel_use(backend, program, defines)
    declared = {c.hash for c in use.channels}
    for name, var, by_cu in use.calls:
        assert var is not None and var.hash in declared, (f"{name} on something not declared"
                                                          " by CHANNEL")
        assert var.semantic_parent.kind == parser.ci.CursorKind.TRANSLATION_UNIT
        assert by_cu == be.channel_array, f"{name}({var.spelling}): compute-unit index"


@pytest.mark.parametrize("backend, program, defines", DEFAULT_CASES)
def test_channels_are_replicated_per_compute_unit_only_on_intel(parser, backend, program, defines):
    be = BACKENDS[backend]
    ci = parser.ci
    use = parser.channel_use(backend, program, defines)
    for var in use.channels:
        if be.channel_array:
            assert var.type.kind == ci.TypeKind.CONSTANTARRAY
            assert var.type.get_array_size() == compute_units(defines), var.spelling
        else:
            assert var.type.kind != ci.TypeKind.CONSTANTARRAY, var.spelling


@pytest.mark.parametrize("backend", BACKENDS)
def test_tracking_pipeline_moves_all_six_channels_through_the_vendor_primitives(parser, backend):
    be = BACKENDS[backend]
    program = "tracking/pipeline.cl"
    defines = define_sets(param_table(program), backend)[0]
    use = parser.channel_use(backend, program, defines)
    calls = Counter(name for name, _v, _c in use.calls)
    assert len(use.channels) == 6
    assert calls[be.read] == 6 and calls[be.write] == 6
    # each channel is written by one stage and read by one stage
    per_channel = Counter((name, var.spelling) for name, var, _c in use.calls)
    assert set(per_channel.values()) == {1}


BAD_STAGE = """
#include "common/channels.h"
CHANNEL(ch_probe, int, 8)
STAGE_KERNEL void bad(const uint n CH_OUT(ch_probe, int))
{
    CH_OPEN(ch_probe);
    for (uint i = 0; i < n; ++i) {
        const float4 v = (float4)(1.0f);
        CH_WRITE(ch_probe, v);
    }
    CH_CLOSE_WRITE(ch_probe);
}
"""


@pytest.mark.parametrize("backend", BACKENDS)
def test_vendor_shim_rejects_writing_the_wrong_type_into_a_channel(parser, backend):
    """The shims are not blind: a float4 written into an int channel is a parse error."""
    tu = parser.parse(backend, "tracking/__shim_probe__.cl", {}, source=BAD_STAGE)
    errors = parser.errors(tu)
    assert errors and any("float4" in e for e in errors), errors


# ------------------------------------------------------------ vendor names stay in one file ---
VENDOR_NAMES = [
    r"\bLSD_BACKEND\w*",
    r"\b\w+_intel\b", r"\bcl_intel_\w+", r"\bchannel\b", r"\bget_compute_id\b",
    r"\bpipe\b", r"\b(?:read|write)_pipe\w*", r"\bxcl_\w+",
    r"\b(?:max_global_work_dim|num_compute_units|autorun|uses_global_work_offset|numbanks)\b",
    r"#\s*pragma\s+(?:ii|ivdep|loop_coalesce|max_concurrency|HLS)\b",
    r"_Pragma\s*\(\s*\"\s*(?:ii|ivdep|loop_coalesce|max_concurrency|HLS)\b",
    r"\b__(?:xilinx|XILINX|INTELFPGA|ALTERA|FPGA)\w*",
    r"(?i)\b(?:intel|xilinx|altera|vitis|aocl)\b",
]


def strip_comments(text: str) -> str:
    """Comments blanked, line structure kept (so reported line numbers stay right)."""
    def blank(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m.group(0))
    return re.sub(r"/\*.*?\*/|//[^\n]*", blank, text, flags=re.S)


def test_no_kernel_file_but_the_channel_layer_names_a_vendor():
    """Stage bodies never #ifdef on vendors: only kernels/common/channels.h knows them."""
    layer = KERNEL_DIR / "common" / "channels.h"
    found = []
    for path in sorted(p for p in KERNEL_DIR.rglob("*") if p.is_file() and p != layer):
        code = strip_comments(path.read_text(errors="replace"))
        for lineno, line in enumerate(code.splitlines(), 1):
            for pattern in VENDOR_NAMES:
                for m in re.finditer(pattern, line):
                    found.append(f"{path.relative_to(KERNEL_DIR.parent)}:{lineno}: {m.group(0)}")
    assert not found, "vendor names outside kernels/common/channels.h:\n" + "\n".join(found)


def test_vendor_name_scan_sees_a_stage_that_ifdefs_on_a_backend():
    code = strip_comments("/* intel */\n#if LSD_BACKEND == LSD_BACKEND_INTEL\n"
                          "  write_channel_intel(c, v);\n")
    hits = [m.group(0) for line in code.splitlines()
            for p in VENDOR_NAMES for m in re.finditer(p, line)]
    assert "LSD_BACKEND" in hits and "LSD_BACKEND_INTEL" in hits and "write_channel_intel" in hits
    assert "intel" not in hits  # the comment is not code
