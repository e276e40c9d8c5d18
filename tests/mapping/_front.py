"""Helpers of the front-stage tests (unpack, check, epipolar): run one stage kernel alone.

* :func:`stage_program` builds ``kernels/mapping/<stage>.cl`` for one parameter set.
* :func:`cu_rows`, :func:`cu_blocks`: the rows of each compute unit at a window depth and a
  per-pixel (H, W) array cut into those rows' blocks (what the upstream stage would send).
* :func:`run_stage`: the stage kernel with the host at both ends of its channels
  (``lsdflow.mapping.graph.stage_graph``; FIFOs written with ``host_write``, drained with
  ``host_read``, counters checked with ``Fifos.check``); returns per-CU output arrays.
* :func:`assert_fields`: field-by-field comparison of structured arrays whose failure message names
  the pixel (y, x), both values and their bits; floats bit for bit.
* :func:`device_buffer`: a read-only copy of a host array.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pyopencl as cl

from lsdflow.mapping.graph import stage_graph
from lsdflow.mapping.layout import band_rows, bands
from lsdflow.mapping.params import MAPPING_PARAMS
from lsdflow.mapping.types import from_blocks, to_blocks

from bitexact import assert_bitexact


def stage_program(runtime, stage: str, unroll: int, compute_units: int, fixed_point: int = 0,
                  gather: int = 0):
    values = MAPPING_PARAMS.resolve({"MAP_UNROLL": unroll, "MAP_CU": compute_units,
                                     "MAP_FIXED_POINT": fixed_point, "MAP_GATHER": gather})
    return runtime.program(f"mapping/{stage}.cl", MAPPING_PARAMS.defines(values))


def device_buffer(runtime, array: np.ndarray) -> cl.Buffer:
    mf = cl.mem_flags
    a = np.ascontiguousarray(array)
    if a.nbytes == 0:
        a = np.zeros(1, np.uint8)
    return cl.Buffer(runtime.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)


def cu_rows(height: int, compute_units: int, depth: int) -> list[tuple[int, int]]:
    """[r0, r1) of every compute unit at window ``depth``."""
    b = bands(height, compute_units)
    return [band_rows(b, c, depth, height) for c in range(compute_units)]


def cu_blocks(pixels: np.ndarray, compute_units: int, depth: int, unroll: int) -> list[np.ndarray]:
    """(H, W) per-pixel structs -> one block array per compute unit (its rows at ``depth``)."""
    H = pixels.shape[0]
    return [to_blocks(np.ascontiguousarray(pixels[r0:r1]).reshape(-1), unroll)
            for r0, r1 in cu_rows(H, compute_units, depth)]


def run_stage(runtime, launcher_cls, program, compute_units: int, unroll: int,
              inputs: Mapping[str, Sequence[np.ndarray]], args: Mapping[str, object],
              capacity: Mapping[str, int], fast_unroll: int = 8,
              fixed_point: bool = False) -> dict[str, list[np.ndarray]]:
    """Run one stage kernel alone; return each output channel's elements per compute unit.

    ``inputs[ch][c]`` are the elements the host writes for compute unit ``c``; ``capacity[ch]``
    the FIFO size per compute unit of every channel of the stage. Raises ChannelError unless the
    kernel read exactly what was written and wrote no more than the capacity.
    """
    q = runtime.queue
    graph = stage_graph(launcher_cls.kernel_name, compute_units, unroll, fast_unroll, fixed_point)
    fifos = graph.allocate(runtime.context, dict(capacity))
    launcher = launcher_cls(program, fifos)
    fifos.reset(q)
    for name in launcher_cls.inputs:
        fifos.host_write(q, name, list(inputs[name]))
    launcher(q, compute_units, **args)
    out = {name: fifos.host_read(q, name) for name in launcher_cls.outputs}
    fifos.fetch_status(q)
    fifos.check()
    return out


def unblock(blocks: np.ndarray, struct: str, unroll: int) -> np.ndarray:
    return from_blocks(blocks, struct, unroll)


def assert_fields(actual: np.ndarray, expected: np.ndarray, what: str, where,
                  limit: int = 6) -> None:
    """Every (nested) field of two structured arrays equal: ints exactly, floats bit for bit
    (NaN payloads and -0.0 included; tests/bitexact.py).

    ``where(i)`` names element ``i`` (e.g. its pixel) in the failure message.
    """
    assert_bitexact(actual, expected, what, where=where, limit=limit)


def pixel_namer(r0: int, width: int):
    """where(i) for element i of rows [r0, ...) flattened: 'pixel (y, x)'."""
    return lambda i: f"pixel (y={r0 + int(i) // width}, x={int(i) % width})"
