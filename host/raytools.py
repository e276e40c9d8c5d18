"""Ray, optional and imported only when asked for (``pip install 'lsdflow[ray]'``).

``--ray ADDRESS``: a running cluster's address, ``auto`` (the cluster this machine belongs to,
``ray start`` having been run) or ``local`` (start a private one-machine Ray here, as the tests
do). Nothing else in lsdflow imports Ray.
"""
from __future__ import annotations

import os

from .errors import InputError


#: seconds to wait for a TCP connection to a cluster address before Ray is asked to connect
#: (Ray itself retries an unreachable address for minutes)
PROBE_TIMEOUT_S = 5.0


def check_reachable(address: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Refuse a ``HOST:PORT`` (or ``ray://HOST:PORT``) address that is malformed or that nothing
    listens on, within ``timeout`` seconds; ``local`` and ``auto`` are not probed."""
    import socket

    if address in ("local", "auto"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and host and port.isdigit() and 0 < int(port) < 65536):
        raise InputError(f"--ray {address}: expected HOST:PORT, ray://HOST:PORT, auto or local")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise InputError(f"--ray {address}: cannot connect ({why})") from None


def ray_init(address: str):
    """The ``ray`` module, connected to ``address`` (see the module docstring)."""
    check_reachable(address)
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
