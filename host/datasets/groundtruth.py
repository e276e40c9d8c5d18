"""Ground-truth poses of a sequence as the SLAM loop uses them (any reader with ``groundtruth_for``)."""
from __future__ import annotations

import numpy as np

from lsdflow.errors import InputError
from lsdflow.lie import SE3


def groundtruth_matrices(seq, source: str) -> np.ndarray:
    """Camera-to-world 4x4 per frame of ``seq``, with world = the first camera.

    Each frame takes the ground-truth pose the reader associates with its timestamp
    (``seq.groundtruth_for``: the nearest one within 0.02 s); InputError naming ``source`` (the
    ground-truth file) if any frame has none.
    """
    gt = seq.groundtruth_for(seq.timestamps)
    missing = np.flatnonzero(~np.all(np.isfinite(gt), axis=1))
    if len(missing):
        raise InputError(f"{source}: --pose-source groundtruth needs a ground-truth pose for every "
                         f"frame; {len(missing)} frame(s) have none within 0.02 s (first: frame "
                         f"{int(missing[0])}, t = {seq.timestamps[missing[0]]:.6f})")
    M = np.array([SE3.from_tum(*g).matrix() for g in gt])
    return np.linalg.inv(M[0]) @ M
