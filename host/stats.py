"""Summary statistics of timing series, one definition for every report (stats.json, bench, tune)."""
from __future__ import annotations

import numpy as np


def percentiles(values, empty: float | None = None) -> dict:
    """``median``, ``p95``, ``p99``, ``mean`` and ``max`` of ``values`` (float64).

    No values: ``{}``, or every key set to ``empty`` when it is given (e.g. NaN, which the JSON
    writers turn into null), for a caller that indexes the keys."""
    a = np.asarray(values, np.float64)
    if a.size == 0:
        return {} if empty is None else dict.fromkeys(("median", "p95", "p99", "mean", "max"), empty)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "p99": float(np.percentile(a, 99)), "mean": float(a.mean()), "max": float(a.max())}
