"""SE(3) and Sim(3) rigid and similarity transforms in float64 NumPy, in the Sophus conventions.

The tracker, the keyframe graph and the trajectory writer all pass poses around as :class:`SE3`
or :class:`Sim3` values; this module is the one place that knows their maths.

Conventions
-----------
* A rotation is a 3x3 orthonormal matrix with determinant +1. A rotation vector ``w`` is
  axis * angle (radians); :func:`so3_exp` maps it to a rotation (Rodrigues) and :func:`so3_log`
  maps back with the angle in [0, pi].
* Quaternions are ``(x, y, z, w)`` (the order of TUM trajectory files), unit length, ``w >= 0``.
* SE(3) tangent vectors are ``xi = (v, w)``: translation part first, then rotation (Sophus).
  ``exp(xi) = [[exp(w), J(w) v], [0, 1]]`` where ``J`` is the left Jacobian of SO(3)
  (:func:`so3_left_jacobian`), so ``exp`` is the matrix exponential of the 4x4 generator
  ``[[hat(w), v], [0, 0]]``.
* Sim(3) tangent vectors are ``xi = (v, w, sigma)`` with ``sigma = log(scale)`` as the 7th entry
  (Sophus). ``exp(xi) = [[e^sigma exp(w), W(w, sigma) v], [0, 1]]``, the matrix exponential of
  ``[[hat(w) + sigma I, v], [0, 0]]``, with ``W = integral_0^1 e^(s sigma) exp(s hat(w)) ds``
  (:func:`sim3_w_matrix`). A Sim(3) element maps ``p -> s R p + t``.
* ``a @ b`` is the matrix product: ``(a @ b).act(p) == a.act(b.act(p))``. The project applies
  increments on the left, ``T <- exp(delta) @ T``; nothing here enforces that.
* ``T.adjoint()`` satisfies ``T @ exp(xi) @ T.inverse() == exp(T.adjoint() @ xi)``.

Numerics
--------
The coefficient functions of Rodrigues' formula and of the Jacobians switch to Taylor series
below an angle of ``_SERIES_EPS``; there each series is carried far enough that its truncation
error is below double precision. ``so3_log`` goes through the quaternion (largest-diagonal branch,
then ``2 atan2(|q_v|, q_w)``), which is accurate at angle 0 and near pi alike. The Sim(3)
coefficients are written in a form without cancellation when only one of the angle and sigma
is small, and use a double series in (sigma, angle) when both are (``|(sigma, angle)| <
_SIM3_SERIES_EPS``).

Errors
------
Wrong shapes, non-finite values, non-positive scales, reflections and similar misuse raise
``ValueError`` with a message naming the argument. These are programming errors, not user input,
so they are not :mod:`lsdflow.errors` classes; code that reads poses from files wraps them.
"""
from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Below this angle (radians) the SO(3) coefficient functions use their Taylor series.
_SERIES_EPS = 1e-2
#: Below this |(sigma, angle)| the Sim(3) W coefficients use a double series in sigma and angle.
_SIM3_SERIES_EPS = 1e-2
#: Total degree in (sigma, angle) kept in the Sim(3) double series (truncation ~ 1e-19 relative).
_SIM3_SERIES_ORDER = 6
#: Largest |R^T R - I| entry the SE3/Sim3 constructors accept (use from_matrix to repair more).
_ROTATION_TOL = 1e-6
#: Largest deviation of a 4x4 matrix's bottom row from (0, 0, 0, 1) that from_matrix accepts.
_BOTTOM_ROW_TOL = 1e-9
#: Largest deviation of a singular value from 1 that SE3.from_matrix accepts (else it is scaled).
_SE3_SINGULAR_TOL = 1e-2
#: |sigma| above this would overflow exp(sigma) (or its reciprocal) in Sim3.exp.
_MAX_ABS_SIGMA = 700.0

_I3 = np.eye(3)
_I3.flags.writeable = False


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------
def _vector(x: ArrayLike, n: int, name: str) -> Array:
    """``x`` as a new float64 vector of shape (n,), or ValueError naming ``name``."""
    a = np.array(x, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _matrix(x: ArrayLike, shape: tuple[int, int], name: str) -> Array:
    """``x`` as a new float64 matrix of the given shape, or ValueError naming ``name``."""
    a = np.array(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def _scalar(x: float, name: str) -> float:
    """``x`` as a finite Python float, or ValueError naming ``name``."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {a.shape}")
    value = float(a)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _points(p: ArrayLike) -> Array:
    """Points of shape (3,) or (N, 3) as float64 (no copy when already float64)."""
    a = np.asarray(p, dtype=np.float64)
    if not (a.shape == (3,) or (a.ndim == 2 and a.shape[1] == 3)):
        raise ValueError(f"points must have shape (3,) or (N, 3), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("points must be finite")
    return a


def _check_rotation(R: Array, name: str) -> None:
    """ValueError unless ``R`` is orthonormal within _ROTATION_TOL with determinant +1."""
    err = float(np.abs(R.T @ R - _I3).max())
    if err > _ROTATION_TOL:
        raise ValueError(
            f"{name} is not orthonormal (max |R^T R - I| = {err:.3g} > {_ROTATION_TOL:g}); "
            "use from_matrix to re-orthonormalise"
        )
    if np.linalg.det(R) <= 0.0:
        raise ValueError(f"{name} has determinant <= 0 (a reflection, not a rotation)")


def _read_only(a: Array) -> Array:
    a.flags.writeable = False
    return a


# --------------------------------------------------------------------------------------------
# Scalar coefficient functions of the angle theta >= 0
# --------------------------------------------------------------------------------------------
def _sinc(theta: float) -> float:
    """sin(theta) / theta."""
    if theta < _SERIES_EPS:
        t2 = theta * theta
        return 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)))
    return math.sin(theta) / theta


def _one_minus_cos_over_sq(theta: float) -> float:
    """(1 - cos(theta)) / theta^2, written as sinc(theta/2)^2 / 2 (no cancellation)."""
    return 0.5 * _sinc(0.5 * theta) ** 2


def _theta_minus_sin_over_cube(theta: float) -> float:
    """(theta - sin(theta)) / theta^3."""
    if theta < _SERIES_EPS:
        t2 = theta * theta
        return (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0 * (1.0 - t2 / 110.0)))) / 6.0
    return (theta - math.sin(theta)) / theta**3


def _left_jacobian_inverse_coefficient(theta: float) -> float:
    """(1 - (theta/2) cot(theta/2)) / theta^2, the W^2 coefficient of J^-1 (singular at 2 pi k)."""
    if theta < _SERIES_EPS:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2 * t2 * t2 / 1209600.0
    half = 0.5 * theta
    s = math.sin(half)
    if abs(s) < 1e-12:
        raise ValueError(
            f"the SO(3) left Jacobian is singular at angle {theta!r} (a non-zero multiple of 2 pi)"
        )
    return (1.0 - half * math.cos(half) / s) / (theta * theta)


def _sim3_series_tables(order: int) -> tuple[Array, Array, Array, Array, Array]:
    """Coefficients of the double series of the Sim(3) W coefficients A, B and of C.

    With ``W = C I + A hat(w) + B hat(w)^2`` and ``W = integral_0^1 e^(s sigma) exp(s hat(w)) ds``:
    ``A = sum_{j,k} sigma^j (-theta^2)^k / (j! (2k+1)! (j+2k+2))``,
    ``B = sum_{j,k} sigma^j (-theta^2)^k / (j! (2k+2)! (j+2k+3))``,
    ``C = sum_j sigma^j / (j! (j+1))``, each kept for total degree ``j + 2k <= order``.
    """
    js, ks, a_coeffs, b_coeffs = [], [], [], []
    for j in range(order + 1):
        for k in range((order - j) // 2 + 1):
            sign = -1.0 if k % 2 else 1.0
            js.append(j)
            ks.append(k)
            j_fact = math.factorial(j)
            a_coeffs.append(sign / (j_fact * math.factorial(2 * k + 1) * (j + 2 * k + 2)))
            b_coeffs.append(sign / (j_fact * math.factorial(2 * k + 2) * (j + 2 * k + 3)))
    c_coeffs = [1.0 / (math.factorial(j) * (j + 1)) for j in range(order + 1)]
    return (np.array(js), np.array(ks), np.array(a_coeffs), np.array(b_coeffs), np.array(c_coeffs))


_SIM3_J, _SIM3_K, _SIM3_A_COEFFS, _SIM3_B_COEFFS, _SIM3_C_COEFFS = _sim3_series_tables(
    _SIM3_SERIES_ORDER
)


def _expm1_over(sigma: float) -> float:
    """(e^sigma - 1) / sigma."""
    if abs(sigma) < _SERIES_EPS:
        return float(np.dot(_SIM3_C_COEFFS, sigma ** np.arange(_SIM3_SERIES_ORDER + 1)))
    return math.expm1(sigma) / sigma


def _sim3_w_coefficients(theta: float, sigma: float) -> tuple[float, float, float]:
    """(A, B, C) with ``W(w, sigma) = C I + A hat(w) + B hat(w)^2`` and theta = |w|.

    Closed form (no cancellation unless both theta and sigma are small), with c = sigma^2 + theta^2:
    ``A = (sigma e^sigma sinc - expm1(sigma) + theta^2 e^sigma k) / c``,
    ``B = (C - e^sigma sinc + sigma e^sigma k) / c``, ``C = expm1(sigma) / sigma``,
    where ``sinc = sin(theta)/theta`` and ``k = (1 - cos(theta))/theta^2``.
    """
    c = sigma * sigma + theta * theta
    if c < _SIM3_SERIES_EPS * _SIM3_SERIES_EPS:
        order = np.arange(_SIM3_SERIES_ORDER + 1)
        sigma_pows = sigma**order
        theta2_pows = (theta * theta) ** order
        monomials = sigma_pows[_SIM3_J] * theta2_pows[_SIM3_K]
        a = float(np.dot(_SIM3_A_COEFFS, monomials))
        b = float(np.dot(_SIM3_B_COEFFS, monomials))
        return a, b, float(np.dot(_SIM3_C_COEFFS, sigma_pows))
    scale = math.exp(sigma)
    sinc = _sinc(theta)
    k = _one_minus_cos_over_sq(theta)
    c_coeff = _expm1_over(sigma)
    a = (sigma * scale * sinc - math.expm1(sigma) + theta * theta * scale * k) / c
    b = (c_coeff - scale * sinc + sigma * scale * k) / c
    return a, b, c_coeff


# --------------------------------------------------------------------------------------------
# SO(3)
# --------------------------------------------------------------------------------------------
def _hat(w: Array) -> Array:
    x, y, z = w
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def hat(w: ArrayLike) -> Array:
    """The 3x3 skew-symmetric matrix of ``w``: ``hat(w) @ p == cross(w, p)``."""
    return _hat(_vector(w, 3, "w"))


def vee(W: ArrayLike) -> Array:
    """Inverse of :func:`hat`: the vector of the skew-symmetric part of the 3x3 matrix ``W``."""
    M = _matrix(W, (3, 3), "W")
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def _quadratic_in_hat(w: Array, first: Callable[[float], float],
                      second: Callable[[float], float]) -> Array:
    """``I + first(theta) hat(w) + second(theta) hat(w)^2`` with theta = |w|: the form of
    exp, of the left Jacobian J and of J^-1 on SO(3)."""
    theta = float(np.linalg.norm(w))
    W = _hat(w)
    return _I3 + first(theta) * W + second(theta) * (W @ W)


def _so3_exp(w: Array) -> Array:
    return _quadratic_in_hat(w, _sinc, _one_minus_cos_over_sq)


def so3_exp(w: ArrayLike) -> Array:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues; Taylor series for tiny angles)."""
    return _so3_exp(_vector(w, 3, "w"))


def _rot_to_quat(R: Array) -> Array:
    """Shepperd's method: build 4 q_b q for the b among w, x, y, z with the largest q_b^2."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    branch = int(np.argmax([trace, R[0, 0], R[1, 1], R[2, 2]]))
    if branch == 0:
        q = [R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], 1.0 + trace]
    elif branch == 1:
        q = [1.0 + R[0, 0] - R[1, 1] - R[2, 2], R[0, 1] + R[1, 0], R[0, 2] + R[2, 0],
             R[2, 1] - R[1, 2]]
    elif branch == 2:
        q = [R[0, 1] + R[1, 0], 1.0 - R[0, 0] + R[1, 1] - R[2, 2], R[1, 2] + R[2, 1],
             R[0, 2] - R[2, 0]]
    else:
        q = [R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1.0 - R[0, 0] - R[1, 1] + R[2, 2],
             R[1, 0] - R[0, 1]]
    quat = np.array(q)
    # Every component above is 4 * q_branch * q_i; normalising removes the common factor.
    quat /= np.linalg.norm(quat)
    if quat[3] < 0.0:
        quat = -quat
    return quat


def _stack(x: ArrayLike, shape: tuple[int, ...], name: str) -> Array:
    """``x`` as a new float64 array of shape ``shape`` or ``(..., *shape)``, or ValueError."""
    a = np.array(x, dtype=np.float64)
    if a.shape[a.ndim - len(shape):] != shape:
        dims = ", ".join(map(str, shape))
        raise ValueError(f"{name} must have shape ({dims}) or (..., {dims}), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def rot_to_quat(R: ArrayLike) -> Array:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of the rotation matrix ``R``.

    ``R`` is one 3x3 matrix or a stack ``(..., 3, 3)``; a stack gives ``(..., 4)``, each
    quaternion computed exactly as for a single matrix. The project's one rotation-to-quaternion
    conversion: trajectory files, the evaluation and the synthetic ground truth all use it.
    """
    a = _stack(R, (3, 3), "R")
    if a.ndim == 2:
        return _rot_to_quat(a)
    flat = a.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k, m in enumerate(flat):
        out[k] = _rot_to_quat(m)
    return out.reshape(a.shape[:-2] + (4,))


def _quat_to_rot(q: Array, name: str) -> Array:
    n = float(np.linalg.norm(q))
    if n < 1e-12:
        raise ValueError(f"{name} has zero length and is no rotation")
    x, y, z, w = q / n
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def quat_to_rot(q_xyzw: ArrayLike) -> Array:
    """Rotation matrix of the quaternion ``(x, y, z, w)``; it is normalised first.

    ``q_xyzw`` is one quaternion or a stack ``(..., 4)``; a stack gives ``(..., 3, 3)``, each
    matrix computed exactly as for a single quaternion. The project's one quaternion-to-rotation
    conversion (:meth:`SE3.from_tum` and the evaluation use it).
    """
    q = _stack(q_xyzw, (4,), "q_xyzw")
    if q.ndim == 1:
        return _quat_to_rot(q, "q_xyzw")
    flat = q.reshape(-1, 4)
    out = np.empty((flat.shape[0], 3, 3))
    for k, v in enumerate(flat):
        out[k] = _quat_to_rot(v, f"q_xyzw[{k}]")
    return out.reshape(q.shape[:-1] + (3, 3))


def _so3_log(R: Array) -> Array:
    q = _rot_to_quat(R)
    qv, qw = q[:3], q[3]
    n = float(np.linalg.norm(qv))
    if n < 1e-8:
        # 2 atan(n / qw) / n = (2 / qw) (1 - n^2 / (3 qw^2) + ...), with qw ~ 1 here.
        factor = 2.0 / qw * (1.0 - n * n / (3.0 * qw * qw))
    else:
        factor = 2.0 * math.atan2(n, qw) / n
    return factor * qv


def so3_log(R: ArrayLike) -> Array:
    """Rotation vector (angle in [0, pi]) of the rotation matrix ``R``; accurate near 0 and pi."""
    return _so3_log(_matrix(R, (3, 3), "R"))


def _left_jacobian(w: Array) -> Array:
    return _quadratic_in_hat(w, _one_minus_cos_over_sq, _theta_minus_sin_over_cube)


def so3_left_jacobian(w: ArrayLike) -> Array:
    """Left Jacobian J(w) = sum_k hat(w)^k / (k+1)! of SO(3); SE3.exp uses t = J(w) v."""
    return _left_jacobian(_vector(w, 3, "w"))


def _minus_half(theta: float) -> float:
    return -0.5


def _left_jacobian_inverse(w: Array) -> Array:
    # I + (-0.5) W is I - 0.5 W to the bit (x - y is x + (-y) in IEEE arithmetic)
    return _quadratic_in_hat(w, _minus_half, _left_jacobian_inverse_coefficient)


def so3_left_jacobian_inverse(w: ArrayLike) -> Array:
    """Inverse of :func:`so3_left_jacobian`; defined for angles that are not multiples of 2 pi."""
    return _left_jacobian_inverse(_vector(w, 3, "w"))


def _sim3_w(w: Array, sigma: float) -> Array:
    a, b, c = _sim3_w_coefficients(float(np.linalg.norm(w)), sigma)
    W = _hat(w)
    return c * _I3 + a * W + b * (W @ W)


def sim3_w_matrix(w: ArrayLike, sigma: float) -> Array:
    """``W(w, sigma) = integral_0^1 e^(s sigma) exp(s hat(w)) ds``; Sim3.exp uses t = W v.

    With sigma = 0 it equals :func:`so3_left_jacobian`.
    """
    return _sim3_w(_vector(w, 3, "w"), _scalar(sigma, "sigma"))


def _check_rng(rng: np.random.Generator) -> None:
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")


def _random_rotation(rng: np.random.Generator, rot_scale: float) -> Array:
    """Rotation about a uniformly random axis by an angle uniform in [0, rot_scale]."""
    rot_scale = _scalar(rot_scale, "rot_scale")
    if not 0.0 <= rot_scale <= math.pi:
        raise ValueError(f"rot_scale must lie in [0, pi], got {rot_scale}")
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return _so3_exp(axis * rng.uniform(0.0, rot_scale))


def _random_translation(rng: np.random.Generator, trans_scale: float) -> Array:
    """Translation with independent N(0, trans_scale^2) components."""
    trans_scale = _scalar(trans_scale, "trans_scale")
    if trans_scale < 0.0:
        raise ValueError(f"trans_scale must be >= 0, got {trans_scale}")
    return rng.normal(size=3) * trans_scale


def _fmt(values: Array) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def _positive_scale(s: float) -> float:
    scale = _scalar(s, "s")
    if scale <= 0.0:
        raise ValueError(f"scale s must be > 0, got {scale}")
    return scale


class _RotationTranslation:
    """What SE3 and Sim3 both carry: a rotation R and a translation t (read-only arrays)."""

    __slots__ = ("_R", "_t")

    def _set_checked(self, R: Optional[ArrayLike], t: Optional[ArrayLike]) -> None:
        """R (identity if None) must be a rotation within 1e-6, t (zero if None) a 3-vector."""
        R_arr = np.eye(3) if R is None else _matrix(R, (3, 3), "R")
        t_arr = np.zeros(3) if t is None else _vector(t, 3, "t")
        _check_rotation(R_arr, "R")
        self._R = _read_only(R_arr)
        self._t = _read_only(t_arr)

    @property
    def R(self) -> Array:
        """Rotation matrix (3x3, read-only)."""
        return self._R

    @property
    def t(self) -> Array:
        """Translation (3,, read-only)."""
        return self._t

    def translation_norm(self) -> float:
        return float(np.linalg.norm(self._t))

    def rotation_angle(self) -> float:
        """Rotation angle in radians, in [0, pi]."""
        return float(np.linalg.norm(_so3_log(self._R)))


# --------------------------------------------------------------------------------------------
# SE(3)
# --------------------------------------------------------------------------------------------
class SE3(_RotationTranslation):
    """A rigid transform p -> R p + t. Values are immutable; R and t are read-only arrays."""

    __slots__ = ()

    def __init__(self, R: Optional[ArrayLike] = None, t: Optional[ArrayLike] = None) -> None:
        """``SE3()`` is the identity; ``R`` must be a rotation (within 1e-6), ``t`` a 3-vector."""
        self._set_checked(R, t)

    @classmethod
    def _trusted(cls, R: Array, t: Array) -> "SE3":
        """Build without checks from arrays this module computed (they are taken over)."""
        obj = cls.__new__(cls)
        obj._R = _read_only(R)
        obj._t = _read_only(t)
        return obj

    @classmethod
    def identity(cls) -> "SE3":
        return cls._trusted(np.eye(3), np.zeros(3))

    @classmethod
    def exp(cls, xi: ArrayLike) -> "SE3":
        """exp of the tangent vector ``xi = (v, w)``: R = so3_exp(w), t = J(w) v."""
        x = _vector(xi, 6, "xi")
        v, w = x[:3], x[3:]
        return cls._trusted(_so3_exp(w), _left_jacobian(w) @ v)

    def log(self) -> Array:
        """Tangent vector ``(v, w)`` with |w| <= pi such that ``SE3.exp(log) == self``."""
        w = _so3_log(self._R)
        return np.concatenate([_left_jacobian_inverse(w) @ self._t, w])

    def __matmul__(self, other: "SE3") -> "SE3":
        if not isinstance(other, SE3):
            return NotImplemented
        return SE3._trusted(self._R @ other._R, self._R @ other._t + self._t)

    def inverse(self) -> "SE3":
        Rt = self._R.T.copy()
        return SE3._trusted(Rt, -(Rt @ self._t))

    def act(self, p: ArrayLike) -> Array:
        """Transform points of shape (3,) or (N, 3): R p + t."""
        pts = _points(p)
        if pts.ndim == 1:
            return self._R @ pts + self._t
        return pts @ self._R.T + self._t

    def matrix(self) -> Array:
        """Homogeneous 4x4 matrix [[R, t], [0, 1]] (a new, writable array)."""
        M = np.eye(4)
        M[:3, :3] = self._R
        M[:3, 3] = self._t
        return M

    @classmethod
    def from_matrix(cls, M: ArrayLike) -> "SE3":
        """From a homogeneous 4x4 matrix; R is replaced by the nearest rotation (SVD).

        Rejects a bottom row other than (0, 0, 0, 1), a reflection, and an upper-left block whose
        singular values are not within 1e-2 of 1 (a scaled rotation: use Sim3.from_matrix).
        """
        A, t = _split_homogeneous(M)
        U, S, Vt = np.linalg.svd(A)
        if float(np.abs(S - 1.0).max()) > _SE3_SINGULAR_TOL:
            raise ValueError(
                f"M[:3, :3] has singular values {S.tolist()}, not a rotation; "
                "use Sim3.from_matrix for a scaled rotation"
            )
        return cls._trusted(U @ Vt, t)

    @classmethod
    def from_tum(cls, tx: float, ty: float, tz: float, qx: float, qy: float, qz: float,
                 qw: float) -> "SE3":
        """From the 7 pose fields of a TUM trajectory line (the quaternion is normalised)."""
        t = _vector([tx, ty, tz], 3, "TUM translation (tx, ty, tz)")
        q = _vector([qx, qy, qz, qw], 4, "TUM quaternion (qx, qy, qz, qw)")
        return cls._trusted(_quat_to_rot(q, "TUM quaternion (qx, qy, qz, qw)"), t)

    def to_tum(self) -> tuple[float, float, float, float, float, float, float]:
        """``(tx, ty, tz, qx, qy, qz, qw)`` with qw >= 0, as in a TUM trajectory line."""
        q = _rot_to_quat(self._R)
        t = self._t
        return (float(t[0]), float(t[1]), float(t[2]),
                float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def adjoint(self) -> Array:
        """6x6 Adj with ``T @ exp(xi) @ T^-1 == exp(Adj @ xi)``: [[R, hat(t) R], [0, R]]."""
        adj = np.zeros((6, 6))
        adj[:3, :3] = self._R
        adj[:3, 3:] = _hat(self._t) @ self._R
        adj[3:, 3:] = self._R
        return adj

    def __repr__(self) -> str:
        return f"SE3(t={_fmt(self._t)}, q_xyzw={_fmt(_rot_to_quat(self._R))})"

    @classmethod
    def random(cls, rng: np.random.Generator, trans_scale: float = 1.0,
               rot_scale: float = math.pi) -> "SE3":
        """Random pose: translation ~ N(0, trans_scale^2) per axis, rotation about a uniform
        random axis by an angle uniform in [0, rot_scale] (rot_scale <= pi)."""
        _check_rng(rng)
        R = _random_rotation(rng, rot_scale)
        return cls._trusted(R, _random_translation(rng, trans_scale))


def _split_homogeneous(M: ArrayLike) -> tuple[Array, Array]:
    """Upper-left 3x3 block and translation of a 4x4 homogeneous matrix with det(block) > 0."""
    H = _matrix(M, (4, 4), "M")
    row_err = float(np.abs(H[3] - np.array([0.0, 0.0, 0.0, 1.0])).max())
    if row_err > _BOTTOM_ROW_TOL:
        raise ValueError(f"M's bottom row must be (0, 0, 0, 1), got {H[3].tolist()}")
    A = H[:3, :3].copy()
    if np.linalg.det(A) <= 0.0:
        raise ValueError("M[:3, :3] has determinant <= 0 (a reflection or degenerate)")
    return A, H[:3, 3].copy()


# --------------------------------------------------------------------------------------------
# Sim(3)
# --------------------------------------------------------------------------------------------
class Sim3(_RotationTranslation):
    """A similarity transform p -> s R p + t with scale s > 0. Immutable like :class:`SE3`."""

    __slots__ = ("_s",)

    def __init__(self, R: Optional[ArrayLike] = None, t: Optional[ArrayLike] = None,
                 s: float = 1.0) -> None:
        """``Sim3()`` is the identity; ``R`` a rotation (within 1e-6), ``t`` a 3-vector, s > 0."""
        self._set_checked(R, t)
        self._s = _positive_scale(s)

    @classmethod
    def _trusted(cls, R: Array, t: Array, s: float) -> "Sim3":
        obj = cls.__new__(cls)
        obj._R = _read_only(R)
        obj._t = _read_only(t)
        obj._s = float(s)
        return obj

    @property
    def s(self) -> float:
        """Scale (> 0)."""
        return self._s

    @property
    def scale(self) -> float:
        """Scale (> 0); the same as ``s``."""
        return self._s

    @classmethod
    def identity(cls) -> "Sim3":
        return cls._trusted(np.eye(3), np.zeros(3), 1.0)

    @classmethod
    def exp(cls, xi: ArrayLike) -> "Sim3":
        """exp of ``xi = (v, w, sigma)``: R = so3_exp(w), s = e^sigma, t = W(w, sigma) v."""
        x = _vector(xi, 7, "xi")
        v, w, sigma = x[:3], x[3:6], float(x[6])
        if abs(sigma) > _MAX_ABS_SIGMA:
            raise ValueError(f"xi[6] = sigma = {sigma} is outside [-700, 700] (scale overflows)")
        return cls._trusted(_so3_exp(w), _sim3_w(w, sigma) @ v, math.exp(sigma))

    def log(self) -> Array:
        """Tangent vector ``(v, w, sigma)`` with |w| <= pi such that ``Sim3.exp(log) == self``."""
        w = _so3_log(self._R)
        sigma = math.log(self._s)
        v = np.linalg.solve(_sim3_w(w, sigma), self._t)
        return np.concatenate([v, w, [sigma]])

    def __matmul__(self, other: "Sim3") -> "Sim3":
        if not isinstance(other, Sim3):
            return NotImplemented
        return Sim3._trusted(self._R @ other._R, self._s * (self._R @ other._t) + self._t,
                             self._s * other._s)

    def inverse(self) -> "Sim3":
        Rt = self._R.T.copy()
        inv_s = 1.0 / self._s
        return Sim3._trusted(Rt, -inv_s * (Rt @ self._t), inv_s)

    def act(self, p: ArrayLike) -> Array:
        """Transform points of shape (3,) or (N, 3): s R p + t."""
        pts = _points(p)
        if pts.ndim == 1:
            return self._s * (self._R @ pts) + self._t
        return self._s * (pts @ self._R.T) + self._t

    def matrix(self) -> Array:
        """Homogeneous 4x4 matrix [[s R, t], [0, 1]] (a new, writable array)."""
        M = np.eye(4)
        M[:3, :3] = self._s * self._R
        M[:3, 3] = self._t
        return M

    @classmethod
    def from_matrix(cls, M: ArrayLike) -> "Sim3":
        """From a homogeneous 4x4 matrix [[s R, t], [0, 1]]: SVD of the block gives R (nearest
        rotation) and s (mean singular value). Rejects a bad bottom row and reflections."""
        A, t = _split_homogeneous(M)
        U, S, Vt = np.linalg.svd(A)
        return cls._trusted(U @ Vt, t, float(np.mean(S)))

    def adjoint(self) -> Array:
        """7x7 Adj with ``T @ exp(xi) @ T^-1 == exp(Adj @ xi)``:
        [[s R, hat(t) R, -t], [0, R, 0], [0, 0, 1]]."""
        adj = np.zeros((7, 7))
        adj[:3, :3] = self._s * self._R
        adj[:3, 3:6] = _hat(self._t) @ self._R
        adj[:3, 6] = -self._t
        adj[3:6, 3:6] = self._R
        adj[6, 6] = 1.0
        return adj

    @classmethod
    def from_se3(cls, T: SE3, s: float = 1.0) -> "Sim3":
        """The similarity with T's rotation and translation and scale ``s``."""
        if not isinstance(T, SE3):
            raise ValueError(f"T must be an SE3, got {type(T).__name__}")
        return cls._trusted(T.R.copy(), T.t.copy(), _positive_scale(s))

    def to_se3(self) -> SE3:
        """The rigid transform with this rotation and translation (the scale is dropped)."""
        return SE3._trusted(self._R.copy(), self._t.copy())

    def __repr__(self) -> str:
        return (f"Sim3(t={_fmt(self._t)}, q_xyzw={_fmt(_rot_to_quat(self._R))}, "
                f"s={self._s:.6g})")

    @classmethod
    def random(cls, rng: np.random.Generator, trans_scale: float = 1.0,
               rot_scale: float = math.pi, log_scale_scale: float = 0.5) -> "Sim3":
        """Random similarity as :meth:`SE3.random`, with log(s) uniform in
        [-log_scale_scale, log_scale_scale]."""
        _check_rng(rng)
        log_scale_scale = _scalar(log_scale_scale, "log_scale_scale")
        if not 0.0 <= log_scale_scale <= _MAX_ABS_SIGMA:
            raise ValueError(f"log_scale_scale must lie in [0, 700], got {log_scale_scale}")
        R = _random_rotation(rng, rot_scale)
        t = _random_translation(rng, trans_scale)
        return cls._trusted(R, t, math.exp(rng.uniform(-log_scale_scale, log_scale_scale)))
