"""Launcher of Sim(3) stage 3, frame-cache interpolation (kernels/sim3/interp.cl): the tracking
interp stage's arguments and channels (host/tracking/interp.py) under its own kernel name.

Reference: host/reference/sim3/interp.py. Test: tests/sim3/test_interp.py.
"""
from __future__ import annotations

from ..tracking.interp import TrackInterp


class Sim3Interp(TrackInterp):
    kernel_name = "sim3_interp"
