"""One stage kernel of a reduction pipeline alone, the host standing in for its neighbours:
the ``stage_graph`` FIFOs are filled with ``host_write`` and drained with ``host_read``, and the
channel counters are checked. Shared by tests/tracking/conftest.py and tests/sim3/conftest.py;
import it as ``import stage_harness`` (``tests/`` is on ``sys.path`` like ``bitexact``).
"""
from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
import pyopencl as cl

from lsdflow.channels import ChannelGraph
from lsdflow.opencl import Runtime
from lsdflow.reduction import ElementTypes


def run_stage(runtime: Runtime, launcher_cls, program: cl.Program, compute_units: int,
              unroll: int, n_blk: int, inputs: Mapping[str, np.ndarray],
              args: Mapping[str, object], *, stage_graph: Callable[..., ChannelGraph],
              types: ElementTypes, structs: Mapping[str, str]) -> dict[str, np.ndarray]:
    """Run one stage kernel alone; return its output channels as per-point arrays (all slots).

    ``inputs`` holds, for every input channel of the stage, a per-point array of
    ``CU * n_blk * unroll`` slots; slot s goes to compute unit s // (n_blk * unroll). ``args``
    are the ordinary kernel arguments other than ``n_blk``. ``stage_graph``, ``types`` and
    ``structs`` (channel -> element struct) are the pipeline's. Raises ChannelError (via
    ``Fifos.check``) if the kernel read or wrote a different number of blocks than it should.
    """
    q = runtime.queue
    graph = stage_graph(launcher_cls.kernel_name, compute_units, unroll)
    fifos = graph.allocate(runtime.context, n_blk)
    launcher = launcher_cls(program, fifos)
    fifos.reset(q)
    for name in launcher_cls.inputs:
        blocks = types.to_blocks(inputs[name], structs[name], unroll)
        if len(blocks) != compute_units * n_blk:
            raise ValueError(f"{name}: {len(blocks)} blocks, expected {compute_units * n_blk}")
        fifos.host_write(q, name, [blocks[c * n_blk:(c + 1) * n_blk] for c in range(compute_units)])
    launcher(q, compute_units, n_blk=np.uint32(n_blk), **args)
    outputs = {}
    for name in launcher_cls.outputs:
        per_cu = fifos.host_read(q, name)
        outputs[name] = types.from_blocks(np.concatenate(per_cu), structs[name], unroll)
    fifos.fetch_status(q)
    fifos.check()
    return outputs
