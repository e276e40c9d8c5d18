"""Base class of the stage launchers: one small class per kernel (pyopencl transpose.py style).

A launcher names its kernel, its ordinary arguments and its channels (inputs, then outputs, in
kernel-signature order). Arguments are bound once and only the ones that change are re-set
between runs: pyopencl's ``kernel(queue, ...)`` re-sets every argument on every call, which
costs tens of microseconds per kernel, and the tracking LM loop runs a pipeline dozens of times
per frame.
"""
from __future__ import annotations

from typing import Any, ClassVar, Mapping

import pyopencl as cl

from .channels import Fifos


class StageLauncher:
    kernel_name: ClassVar[str]
    #: ordinary kernel arguments, in signature order (channels follow them)
    args: ClassVar[tuple[str, ...]]
    inputs: ClassVar[tuple[str, ...]] = ()
    outputs: ClassVar[tuple[str, ...]] = ()

    def __init__(self, program: cl.Program, fifos: Fifos | None = None):
        self.kernel = cl.Kernel(program, self.kernel_name)
        self.fifos = fifos
        self._index = {name: i for i, name in enumerate(self.args)}
        channels = self.inputs + self.outputs
        if channels:
            if fifos is None:
                raise ValueError(f"{self.kernel_name} has channels {channels}; pass the pipeline's Fifos")
            fifos.graph.check_stage(self.kernel_name, self.inputs, self.outputs)
            for k, value in enumerate(fifos.stage_args(channels)):
                self.kernel.set_arg(len(self.args) + k, value)

    def set(self, **values: Any) -> "StageLauncher":
        """Set ordinary arguments by name (scalars as NumPy scalars, structs as np.void)."""
        for name, value in values.items():
            try:
                i = self._index[name]
            except KeyError:
                raise TypeError(f"{self.kernel_name} has no argument {name!r} (has {self.args})") from None
            self.kernel.set_arg(i, value)
        return self

    def bind(self, values: Mapping[str, Any]) -> "StageLauncher":
        """Set the arguments this kernel has among ``values`` (a pipeline's named values, shared
        by all its kernels); the others are left to the kernels that have them."""
        for name, value in values.items():
            i = self._index.get(name)
            if i is not None:
                self.kernel.set_arg(i, value)
        return self

    def enqueue(self, queue: cl.CommandQueue, compute_units: int = 1) -> cl.Event:
        """Run the single-work-item kernel once per compute unit (global size CU, local size 1)."""
        return cl.enqueue_nd_range_kernel(queue, self.kernel, (compute_units,), (1,))

    def __call__(self, queue: cl.CommandQueue, compute_units: int = 1, **values: Any) -> cl.Event:
        self.set(**values)
        return self.enqueue(queue, compute_units)
