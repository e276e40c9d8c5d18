"""Where the package's data lives: the OpenCL sources and the tuning files.

Both ship inside the installed package (``lsdflow/kernels/``, ``lsdflow/tuning/``, package data:
see ``pyproject.toml``) and are found through the import system, so a wheel, ``pip install .``
and an editable install of a checkout (where they are the repository's ``kernels/`` and
``tuning/``) all resolve them the same way.
"""
from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

from .errors import LsdflowError


@lru_cache(maxsize=None)
def data_dir(name: str) -> Path:
    """The folder of the data package ``lsdflow.<name>`` (``kernels`` or ``tuning``)."""
    spec = importlib.util.find_spec(f"{__package__}.{name}")
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    for loc in locations:
        if Path(loc).is_dir():
            return Path(loc).resolve()
    raise LsdflowError(f"lsdflow is installed without its {name}/ folder (package data "
                       f"{__package__}.{name} not found): reinstall it with pip")


def kernel_dir() -> Path:
    """``kernels/``: the OpenCL sources, laid out as in the repository."""
    return data_dir("kernels")


def tuning_dir() -> Path:
    """``tuning/``: the project's tuning-result files."""
    return data_dir("tuning")
