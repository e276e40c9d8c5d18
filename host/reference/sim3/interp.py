"""Reference of kernels/sim3/interp.cl: the tracking core's interpolation, unchanged."""
from __future__ import annotations

from ..tracking.interp import track_interp as sim3_interp

__all__ = ["sim3_interp"]
