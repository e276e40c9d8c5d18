"""Byte-for-byte comparison of kernel outputs with their NumPy references.

The project's standard on PoCL is bit-exactness: the kernels and the references do the same
float32 operations in the same order (FP_CONTRACT OFF), so every float output must have the same
bits, NaN payloads and the sign of zero included. :func:`assert_bitexact` compares two arrays
(plain or structured, nested fields and sub-array fields included) that way: every float leaf as
its unsigned integer bit pattern, every integer leaf exactly. On a mismatch the message names the
array and field, how many elements differ, and for the first few the index (or what ``where``
calls it), both values and both bit patterns in hex.

Import it as ``from bitexact import assert_bitexact`` (``tests/`` is on ``sys.path`` like
``params_header``).
"""
from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

_UINT = {2: np.uint16, 4: np.uint32, 8: np.uint64}


def bits(a: np.ndarray) -> np.ndarray:
    """The bit patterns of a float array (same shape, unsigned ints); other arrays unchanged."""
    a = np.ascontiguousarray(a)
    if a.dtype.kind == "f":
        return a.view(_UINT[a.dtype.itemsize])
    return a


def _leaves(a: np.ndarray, prefix: str = "") -> Iterator[tuple[str, np.ndarray]]:
    if a.dtype.names is None:
        yield prefix.rstrip("."), a
        return
    for name in a.dtype.names:
        yield from _leaves(a[name], f"{prefix}{name}.")


def _fmt(v) -> str:
    v = np.asarray(v)
    if v.dtype.kind == "f":
        width = 2 * v.dtype.itemsize
        return f"{v.item()!r} (0x{int(bits(v.reshape(1))[0]):0{width}x})"
    return repr(v.item())


def first_differences(got: np.ndarray, want: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """[(field, (k, ndim) indices of the differing elements)] for every leaf that differs."""
    out = []
    for (name, g), (_, w) in zip(_leaves(got), _leaves(want)):
        bad = np.argwhere(bits(g) != bits(w))
        if len(bad):
            out.append((name, bad))
    return out


def assert_bitexact(got, want, name: str, where: Callable[[int], str] | None = None,
                    limit: int = 6) -> None:
    """``got`` and ``want`` equal bit for bit: dtype, shape and every leaf's bits.

    ``where(i)`` (optional) names flat element ``i`` of the outer array in the message (a pixel,
    a keypoint, a job); otherwise the index tuple is shown.
    """
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype, f"{name}: dtype {got.dtype} != expected {want.dtype}"
    assert got.shape == want.shape, f"{name}: shape {got.shape} != expected {want.shape}"
    diffs = first_differences(got, want)
    if not diffs:
        return
    lines = []
    outer = got.ndim
    for field, idx in diffs:
        label = f"{name}.{field}" if field else name
        lines.append(f"  {label}: {len(idx)} element(s) differ")
        g = got[field.split(".")[0]] if field else got
        w = want[field.split(".")[0]] if field else want
        for part in field.split(".")[1:] if field else []:
            g, w = g[part], w[part]
        for i in idx[:limit]:
            i = tuple(int(k) for k in i)
            at = repr(i) if len(i) != 1 else str(i[0])
            if where is not None and outer >= 1:
                flat = int(np.ravel_multi_index(i[:outer], got.shape)) if outer else 0
                at = f"{where(flat)}" + (f" {i[outer:]}" if len(i) > outer else "")
            lines.append(f"    [{at}] got {_fmt(g[i])}, want {_fmt(w[i])}")
        if len(idx) > limit:
            lines.append(f"    ... and {len(idx) - limit} more")
    raise AssertionError(f"{name}: not bit-exact:\n" + "\n".join(lines))
