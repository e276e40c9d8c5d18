"""Ray, optional and imported only when asked for (``pip install 'lsdflow[ray]'``).

``--ray ADDRESS``: a running cluster's address, ``auto`` (the cluster this machine belongs to,
``ray start`` having been run) or ``local`` (start a private one-machine Ray here, as the tests
do). Nothing else in lsdflow imports Ray.
"""
from __future__ import annotations

import os

from .errors import InputError


def ray_init(address: str):
    """The ``ray`` module, connected to ``address`` (see the module docstring)."""
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs Ray: pip install 'lsdflow[ray]'") from None
    if not ray.is_initialized():
        env = {k: v for k, v in os.environ.items()
               if k.startswith(("POCL_", "PYOPENCL_")) or k == "MPLBACKEND"}
        kwargs = {"include_dashboard": False, "log_to_driver": False,
                  "runtime_env": {"env_vars": env} if env else None}
        try:
            if address == "local":
                ray.init(num_cpus=max(1, os.cpu_count() or 1), **kwargs)
            else:
                ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise InputError(f"--ray {address}: cannot connect ({exc})") from None
    return ray
