"""The affine brightness model of tracking (beyond LSD-SLAM; DSO's per-frame gain and offset).

A frame's intensities are modelled against its keyframe as ``I_frame ~ a I_keyframe + b``; the
residual stage (kernels/tracking/residual.cl) takes ``a``, ``b`` as runtime arguments and the
accumulator adds, over the in-bounds points with the pose system's weights ``w``, the five sums
``S = sum w``, ``sum w K``, ``sum w K^2``, ``sum w F``, ``sum w K F`` (K keyframe intensity,
F frame intensity at the warped position). :func:`fit_affine` solves the weighted least-squares
fit of (a, b) from them in closed form, regularised towards (1, 0) as DSO's affine prior:

    minimise  sum w (a K + b - F)^2 + S (prior_a (a - 1)^2 + prior_b b^2)

i.e. with the weighted means E[.] = sum w . / S, the 2x2 system

    [E[K^2] + prior_a   E[K]        ] [a]   [E[K F] + prior_a]
    [E[K]               1 + prior_b ] [b] = [E[F]            ]

``prior_a`` is in grey levels squared: it compares with the weighted variance of the keyframe
intensities, so a textureless frame (variance small against it) keeps a near 1 and fits only the
offset. With ``offset=False`` (the ``gain`` mode) the model is a gain only, ``a = sum w F /
sum w K``, ``b = 0``: it needs no variance and is free of the slope's bias (the frame's bilinear
interpolation lowers the contrast at edges but keeps local means; docs/photometric.md). The
result is clamped to ``a_range`` x ``b_range``. The tracker (host/tracker.py) alternates
this fit with the LM pose steps; docs/photometric.md has the scheme and its measurements.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import AFFINE_SUMS

#: the model that changes nothing: the residual stays LSD-SLAM's, bit for bit
IDENTITY = (1.0, 0.0)
#: the model's modes (``lsdflow run --affine MODE``): none, a gain only (b = 0, the ratio of the
#: weighted means), gain and offset (the regularised least-squares fit)
MODES = ("off", "gain", "gain-offset")


@dataclass(frozen=True)
class AffineSettings:
    """Prior and bounds of the brightness fit (docs/photometric.md for the values)."""

    prior_a: float = 10.0                 #: grey levels^2: pull of a towards 1
    prior_b: float = 1e-4                 #: pull of b towards 0, relative to the data (1)
    a_range: tuple[float, float] = (0.5, 2.0)
    b_range: tuple[float, float] = (-64.0, 64.0)
    #: refits at the start of every pyramid level (each one more pass, kept only if the error
    #: drops)
    refits_per_level: int = 1
    #: smallest change of (a, b) that is worth a pass: |da| * 128 + |db| in grey levels
    min_change: float = 0.5
    #: False: a gain-only model, a = sum w F / sum w K and b = 0 (module docstring)
    offset: bool = True


def fit_affine(sums: np.ndarray, s: AffineSettings = AffineSettings()) -> tuple[float, float] | None:
    """(a, b) from a pass's raw sums (its ``TrackResult.sums``), or None without weight."""
    S, SK, SKK, SF, SKF = (float(v) for v in np.asarray(sums, np.float64)[AFFINE_SUMS])
    if not (S > 0 and np.isfinite([S, SK, SKK, SF, SKF]).all()):
        return None
    ek, ekk, ef, ekf = SK / S, SKK / S, SF / S, SKF / S
    if not s.offset:
        a = ef / ek if ek > 0 else float("nan")
        return (float(np.clip(a, *s.a_range)), 0.0) if np.isfinite(a) else None
    m00, m01, m11 = ekk + s.prior_a, ek, 1.0 + s.prior_b
    det = m00 * m11 - m01 * m01
    if not (det > 0 and np.isfinite(det)):
        return None
    v0, v1 = ekf + s.prior_a, ef
    a = (v0 * m11 - m01 * v1) / det
    b = (m00 * v1 - m01 * v0) / det
    if not (np.isfinite(a) and np.isfinite(b)):
        return None
    return (float(np.clip(a, *s.a_range)), float(np.clip(b, *s.b_range)))


def change(ab0: tuple[float, float], ab1: tuple[float, float]) -> float:
    """Size of a change of the model in grey levels at mid-grey: 128 |da| + |db|."""
    return 128.0 * abs(ab1[0] - ab0[0]) + abs(ab1[1] - ab0[1])


def compose_inverse(ab_frame: tuple[float, float], ab_kf: tuple[float, float]) -> tuple[float, float]:
    """A frame's model against a new keyframe from both models against the old one:
    F = a_f K_old + b_f and N = a_k K_old + b_k give F = (a_f / a_k) N + b_f - (a_f / a_k) b_k."""
    r = ab_frame[0] / ab_kf[0]
    return (r, ab_frame[1] - r * ab_kf[1])
