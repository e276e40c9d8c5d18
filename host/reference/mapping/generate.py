"""Reference of kernels/mapping/generate.cl: the sample positions of every scan job.

Flat per-sample form (the kernel's groups of MAP_FAST_UNROLL lanes, padding and end markers are
a matter of packing; the tests convert): sample j (0 <= j < n + 4) of a job lies at
(px + (float)(j - 2) * sx, py + (float)(j - 2) * sy), float32 in that order.
"""
from __future__ import annotations

import numpy as np

f32 = np.float32


def sample_offsets(jobs: np.ndarray) -> np.ndarray:
    """(J + 1,) int64: offsets[j] = first sample of job j, offsets[J] = the number of samples."""
    counts = np.asarray(jobs["n"], np.int64) + 4
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def map_generate(jobs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MAP_JOB (J,) (every n >= 1, no end job) -> (positions (S, 2) float32, offsets (J + 1,))."""
    offsets = sample_offsets(jobs)
    job_of = np.repeat(np.arange(len(jobs)), np.diff(offsets))
    j = np.arange(offsets[-1]) - offsets[:-1][job_of]           # sample index within its job
    t = (j - 2).astype(f32)
    positions = np.empty((len(j), 2), f32)
    positions[:, 0] = jobs["px"][job_of] + t * jobs["sx"][job_of]
    positions[:, 1] = jobs["py"][job_of] + t * jobs["sy"][job_of]
    return positions, offsets
