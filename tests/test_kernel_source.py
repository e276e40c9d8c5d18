"""Runtime.program builds a flattened source: headers inlined with #line marks, no -I folder.

The point: PoCL keys its binary cache by program text and options, so a text that names no folder
builds once for every checkout, installed wheel and CI clone of the same kernels.
"""
from __future__ import annotations

import shutil

import pyopencl as cl
import pytest

from lsdflow.errors import InputError
from lsdflow.opencl import Runtime, _include_guard, flatten_source
from lsdflow.resources import kernel_dir


def _tree(tmp_path, files: dict[str, str]):
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_include_guard_detection():
    assert _include_guard("#ifndef A_H\n#define A_H\nint a;\n#endif\n") == "A_H"
    assert _include_guard("/* head */\n#ifndef A\n#define A 1\n#if B\n#endif\n#endif // A\n") == "A"
    assert _include_guard("#ifndef A\n#define A\n#endif\nint outside;\n") is None
    assert _include_guard("#ifndef A\n#define B\nint a;\n#endif\n") is None
    assert _include_guard("int a;\n") is None


def test_headers_are_inlined_once_with_line_marks(tmp_path):
    root = _tree(tmp_path, {
        "a.h": "#ifndef A_H\n#define A_H\nint a;\n#endif\n",
        "b.h": "#ifndef B_H\n#define B_H\n#include \"a.h\"\nint b;\n#endif\n",
        "x/main.cl": '#include "a.h"\n#include "b.h"\n#include "missing.h"\nint main_;\n',
    })
    text = flatten_source(root, "x/main.cl")
    assert text.count("int a;") == 1 and text.count("int b;") == 1
    assert '#include "missing.h"' in text          # not under the root: left to the compiler
    assert '#line 1 "x/main.cl"' in text and '#line 2 "x/main.cl"' in text
    assert '#line 4 "b.h"' in text                 # back in b.h after a.h (already included)
    assert str(tmp_path) not in text


def test_an_unguarded_file_is_inlined_at_every_include(tmp_path):
    root = _tree(tmp_path, {"body.inc": "X\n", "main.cl": '#include "body.inc"\n#include "body.inc"\n'})
    assert flatten_source(root, "main.cl").count("\nX\n") == 2


def test_an_include_cycle_raises(tmp_path):
    root = _tree(tmp_path, {"a.h": '#include "b.h"\n', "b.h": '#include "a.h"\n', "m.cl": '#include "a.h"\n'})
    with pytest.raises(RuntimeError, match="m.cl -> a.h -> b.h -> a.h"):
        flatten_source(root, "m.cl")


def test_the_text_names_no_folder_so_copies_build_alike(tmp_path):
    copy = tmp_path / "elsewhere" / "kernels"
    shutil.copytree(kernel_dir(), copy)
    for program in ("tracking/fused.cl", "mapping/fused.cl", "mapping/pipeline.cl", "sim3/pipeline.cl"):
        assert flatten_source(copy, program) == flatten_source(kernel_dir(), program), program


def test_a_build_error_names_the_real_file_and_line(tmp_path):
    tree = tmp_path / "kernels"
    shutil.copytree(kernel_dir(), tree)
    header = tree / "tracking" / "types.h"
    lines = header.read_text().splitlines()
    lines.insert(len(lines) - 1, "this is not C;")
    header.write_text("\n".join(lines) + "\n")
    rt = Runtime("basic")
    with pytest.raises(InputError, match=rf"{header}:{len(lines) - 1}:\d+: error:"):
        rt.program("tracking/fused.cl", kernel_dir=tree)


def test_the_project_kernels_build_from_the_flattened_text():
    rt = Runtime("basic")
    prg = rt.program("tracking/fused.cl")
    assert isinstance(prg, cl.Program) and prg.kernel_names
