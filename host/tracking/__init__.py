"""Launchers of the tracking core's stages (``kernels/tracking/``), one module per stage."""
