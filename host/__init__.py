"""lsdflow (the host, ``host/`` in the repository): pyramids, keyframes, the LM loop and the pose graph around the OpenCL dataflow cores."""
from __future__ import annotations

import os

# NumPy's OpenBLAS keeps worker threads spinning after every call (the LM loop solves a 6x6
# system per iteration); on a small machine they steal the cores the OpenCL kernels run on
# (measured: a fifth of the CPU during a mapping update). The host's linear algebra is tiny, so
# one thread is right. Must be set before NumPy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"

# The kernel sources and tuning files are package data: lsdflow.resources.kernel_dir() and
# tuning_dir() find them wherever the package is installed.
