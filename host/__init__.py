"""lsdflow host: pyramids, keyframes, the LM loop and the pose graph around the OpenCL dataflow cores."""
from __future__ import annotations

from pathlib import Path

__version__ = "0.1.0"

#: Repository root (kernels/, tuning/, datasets/ live beside host/).
REPO_ROOT = Path(__file__).resolve().parent.parent
KERNEL_DIR = REPO_ROOT / "kernels"
TUNING_DIR = REPO_ROOT / "tuning"
