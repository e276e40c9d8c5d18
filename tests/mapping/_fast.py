"""Helpers of the fast-part and depth stage tests (generate, fetch, subpixel, lpu, depth).

What lives here
---------------
* :func:`mapping_defines`, :func:`run_stage`: one stage kernel alone, the host standing in for
  its neighbours (host/mapping/graph.py ``stage_graph``; FIFOs filled per compute unit with
  ``host_write``, drained with ``host_read``, counters checked with ``Fifos.check``).
* :func:`scan_jobs`: realistic scan jobs from the rendered keyframe / reference pair: for
  textured pixels that pass makeAndCheckEPL, a scan segment on the reference frame's epipolar
  line through the TRUE match (from the rendered depth), of a chosen number of steps, with the
  keyframe samples interpolated from the keyframe cache at the design's positions.
* :func:`fast_chain`: what every fast-part channel carries for a list of jobs, according to the
  references (groups of ``fast_unroll`` lanes with padding lanes and end markers, as the kernels
  pack them).
* :func:`assert_same`: structured arrays equal field by field, floats BIT FOR BIT (NaN payloads
  and -0.0 count), with a message naming the element, the field, both values and their bits.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pyopencl as cl

from lsdflow.mapping.graph import stage_graph
from lsdflow.mapping.layout import band_rows, bands
from lsdflow.mapping.params import MAPPING_PARAMS
from lsdflow.mapping.types import MAP_JOB, fast_dtypes
from lsdflow.reference.mapping.fetch import map_fetch
from lsdflow.reference.mapping.generate import map_generate
from lsdflow.reference.mapping.lpu import map_lpu
from lsdflow.reference.mapping.subpixel import map_interp_cache, map_subpixel

from bitexact import assert_bitexact

f32 = np.float32

#: the end marker of the sample streams: every lane valid -1, at (8, 8)
END_POSITION = 8.0


# ------------------------------------------------------------------------------- kernels ----
def mapping_defines(unroll: int = 8, fast_unroll: int = 8, compute_units: int = 1,
                    fixed_point: int = 0, gather: int = 0) -> dict:
    values = MAPPING_PARAMS.resolve({"MAP_UNROLL": unroll, "MAP_FAST_UNROLL": fast_unroll,
                                     "MAP_CU": compute_units, "MAP_FIXED_POINT": fixed_point,
                                     "MAP_GATHER": gather})
    return MAPPING_PARAMS.defines(values)


def bands_buffer(runtime, height: int, compute_units: int) -> cl.Buffer:
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                     hostbuf=bands(height, compute_units))


def image_buffer(runtime, image: np.ndarray) -> cl.Buffer:
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(image))


def run_stage(runtime, launcher_cls, program: cl.Program, compute_units: int, unroll: int,
              fast_unroll: int, fixed_point: int, feeds: Mapping[str, Sequence[np.ndarray]],
              args: Mapping[str, object], expected_counts: Mapping[str, Sequence[int]]
              ) -> dict[str, list[np.ndarray]]:
    """Run one stage kernel alone; return each output channel's elements per compute unit.

    ``feeds[name][c]`` is what compute unit ``c`` reads from input ``name`` (end markers
    included); ``expected_counts[name][c]`` sizes the output FIFOs (with room to spare, so a
    kernel that writes too much shows up as a length mismatch). Raises ChannelError (via
    ``Fifos.check``) if the kernel read a different number of elements than it was given.
    """
    q = runtime.queue
    graph = stage_graph(launcher_cls.kernel_name, compute_units, unroll, fast_unroll,
                        bool(fixed_point))
    capacity = {n: max(len(a) for a in feeds[n]) for n in launcher_cls.inputs}
    capacity.update({n: max(expected_counts[n]) + 8 for n in launcher_cls.outputs})
    fifos = graph.allocate(runtime.context, capacity)
    launcher = launcher_cls(program, fifos)
    fifos.reset(q)
    for name in launcher_cls.inputs:
        fifos.host_write(q, name, [np.asarray(a, graph[name].dtype) for a in feeds[name]])
    launcher(q, compute_units, **args)
    out = {name: fifos.host_read(q, name) for name in launcher_cls.outputs}
    fifos.fetch_status(q)
    fifos.check()
    return out


# ------------------------------------------------------------------------------ packing ----
def end_job() -> np.ndarray:
    return np.zeros(1, MAP_JOB)


def with_end_job(jobs: np.ndarray) -> np.ndarray:
    return np.concatenate([np.asarray(jobs, MAP_JOB), end_job()])


def pack(lanes: Mapping[str, np.ndarray], dtype: np.dtype, fast_unroll: int) -> np.ndarray:
    """Flat per-lane fields (length a multiple of ``fast_unroll``) -> groups of ``dtype``."""
    n = len(next(iter(lanes.values())))
    out = np.zeros(n // fast_unroll, dtype)
    for f, v in lanes.items():
        out[f] = v.reshape(-1, fast_unroll) if fast_unroll > 1 else v
    return out


def unpack(groups: np.ndarray) -> dict[str, np.ndarray]:
    """Groups -> flat per-lane fields."""
    return {f: np.ascontiguousarray(groups[f]).reshape(-1) for f in groups.dtype.names}


@dataclass
class Lanes:
    """The lanes of a job list packed into groups: job index, sample index, valid (1 sample,
    0 padding, -1 the end group) and position of every lane, in stream order."""

    job: np.ndarray
    sample: np.ndarray
    valid: np.ndarray
    x: np.ndarray
    y: np.ndarray


def lane_layout(jobs: np.ndarray, positions: np.ndarray, offsets: np.ndarray,
                fast_unroll: int) -> Lanes:
    """The lanes generate.cl emits for ``jobs`` (reference positions), the end group included."""
    n = np.asarray(jobs["n"], np.int64)
    groups = (n + 4 + fast_unroll - 1) // fast_unroll
    lanes_per_job = groups * fast_unroll
    job = np.repeat(np.arange(len(jobs)), lanes_per_job)
    start = np.concatenate([[0], np.cumsum(lanes_per_job)])[:-1]
    sample = np.arange(int(lanes_per_job.sum())) - np.repeat(start, lanes_per_job)
    valid = (sample < (n + 4)[job]).astype(np.int32)
    idx = np.where(valid == 1, offsets[:-1][job] + sample, 0)
    x = np.where(valid == 1, positions[idx, 0] if len(positions) else 0, jobs["px"][job])
    y = np.where(valid == 1, positions[idx, 1] if len(positions) else 0, jobs["py"][job])
    end = np.full(fast_unroll, END_POSITION, f32)
    return Lanes(np.concatenate([job, np.full(fast_unroll, -1)]),
                 np.concatenate([sample, np.full(fast_unroll, -1)]),
                 np.concatenate([valid, np.full(fast_unroll, -1, np.int32)]).astype(np.int32),
                 np.concatenate([x, end]).astype(f32), np.concatenate([y, end]).astype(f32))


def fast_chain(jobs: np.ndarray, ref_cache: np.ndarray, fast_unroll: int) -> dict[str, np.ndarray]:
    """Every fast-part channel's elements for ``jobs`` (one compute unit), by the references.

    Padding lanes and the end group are carried through fetch and subpixel at their positions,
    exactly as the kernels do. Also ``"lanes"`` (:class:`Lanes`), ``"values"`` (flat sample
    values) and ``"offsets"``.
    """
    fixed = ref_cache.dtype == np.uint16
    dt = fast_dtypes(fast_unroll, fixed)
    positions, offsets = map_generate(jobs)
    lanes = lane_layout(jobs, positions, offsets, fast_unroll)
    points = pack({"x": lanes.x, "y": lanes.y, "valid": lanes.valid}, dt["map_points"],
                  fast_unroll)
    win = map_fetch(ref_cache, np.stack([lanes.x, lanes.y], axis=1))
    win["valid"] = lanes.valid
    windows = pack({f: win[f] for f in win.dtype.names}, dt["map_window"], fast_unroll)
    value = map_subpixel(win)
    samples = pack({"value": value, "valid": lanes.valid}, dt["map_samples"], fast_unroll)
    values = map_subpixel(map_fetch(ref_cache, positions))
    matches = map_lpu(jobs, values, offsets) if len(jobs) else np.zeros(0, dt["map_match"])
    return {"ch_epipolar_to_generate": with_end_job(jobs), "ch_generate_to_lpu": with_end_job(jobs),
            "ch_generate_to_fetch": points, "ch_fetch_to_subpixel": windows,
            "ch_subpixel_to_lpu": samples, "ch_lpu_to_depth": matches, "lanes": lanes,
            "values": values, "offsets": offsets}


# --------------------------------------------------------------------------- realistic jobs --
@dataclass
class ScanSet:
    """Scan jobs of keyframe pixels (row-major order) and what the depth stage needs of them."""

    jobs: np.ndarray          # (J,) MAP_JOB
    x: np.ndarray             # (J,) int pixel column
    y: np.ndarray             # (J,) int pixel row
    epx: np.ndarray           # normalised epipolar direction in the keyframe
    epy: np.ndarray
    lam: np.ndarray           # lambda: depth in the reference frame / depth in the keyframe
    epl_length: np.ndarray
    grad_along: np.ndarray
    gx: np.ndarray            # raw central differences of the keyframe at the pixel
    gy: np.ndarray
    true_idepth: np.ndarray   # 1 / rendered keyframe depth
    true_step: np.ndarray     # (float) step of the scan at which the true match lies


def raw_gradients(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw central differences I(x+1) - I(x-1), I(y+1) - I(y-1) (0 on the border), float32."""
    img = np.asarray(image, f32)
    gx = np.zeros_like(img)
    gy = np.zeros_like(img)
    gx[1:-1, 1:-1] = img[1:-1, 2:] - img[1:-1, :-2]
    gy[1:-1, 1:-1] = img[2:, 1:-1] - img[:-2, 1:-1]
    return gx, gy


def _choose_steps(rng: np.random.Generator, count: int, max_steps: int) -> np.ndarray:
    """Scan lengths: mostly short and medium, some long; the first jobs force 1 and the maximum."""
    n = np.where(rng.random(count) < 0.75, rng.integers(2, 16, count),
                 rng.integers(16, max_steps + 1, count))
    n[:count:97] = 1
    n[5:count:89] = max_steps
    return n


def scan_jobs(pair, u, kf_cache: np.ndarray, fraction: float = 0.2, seed: int = 0,
              max_steps: int = 40) -> ScanSet:
    """Realistic jobs for about ``fraction`` of the keyframe pixels that pass makeAndCheckEPL.

    The geometry is float64 (these are test inputs, not a mirror of map_epipolar): epipolar
    direction and the EPL checks as in design 3.3 step 1; lambda at a prior within 5 % of the
    true inverse depth; the scan direction is that of increasing inverse depth on the reference
    epipolar line, the segment of n steps puts the true match at a random step; every sample
    lies in [7, w - 8] x [7, h - 8]. Keyframe samples K_-2..K_2 come from ``kf_cache`` through
    map_interp_cache at (x + k epx lambda, y + k epy lambda) (float32, as map_epipolar computes
    them), and grad_along as design 3.3 step 10. epl_length is n - 2 (at least 0.5): the
    segment without its one-step extensions.
    """
    rng = np.random.default_rng(seed)
    img = pair.kf_image
    h, w = img.shape
    cam = pair.camera
    gxa, gya = raw_gradients(img)
    yy, xx = np.mgrid[0:h, 0:w]
    cand = ((xx >= 8) & (xx < w - 8) & (yy >= 8) & (yy < h - 8) & (pair.maxgrad >= 5)
            & (pair.kf_depth > 0) & (rng.random((h, w)) < fraction))
    ys, xs = np.nonzero(cand)
    gx, gy = gxa[ys, xs].astype(np.float64), gya[ys, xs].astype(np.float64)
    c = np.array([u["c0"], u["c1"], u["c2"]], np.float64)
    epx = -cam.fx * c[0] + c[2] * (xs - cam.cx)
    epy = -cam.fy * c[1] + c[2] * (ys - cam.cy)
    lsq = epx * epx + epy * epy
    g = (gx * epx + gy * epy) ** 2 / lsq
    keep = (lsq >= 1) & (g >= 4) & (g / np.maximum(gx * gx + gy * gy, 1e-30) >= 0.09)
    ys, xs, epx, epy, lsq = ys[keep], xs[keep], epx[keep], epy[keep], lsq[keep]
    epx, epy = epx / np.sqrt(lsq), epy / np.sqrt(lsq)
    rho = 1.0 / pair.kf_depth[ys, xs].astype(np.float64)
    KR = np.array([[u[f"kr{i}{j}"] for j in range(3)] for i in range(3)], np.float64)
    kt = np.array([u["kt0"], u["kt1"], u["kt2"]], np.float64)
    q = np.stack([xs * float(u["fxi"]) + float(u["cxi"]), ys * float(u["fyi"]) + float(u["cyi"]),
                  np.ones(len(xs))])
    p_inf = KR @ q                                                      # (3, J)

    def project(r: np.ndarray) -> np.ndarray:
        p = p_inf + kt[:, None] * r
        return p[:2] / p[2]

    prior = rho * (1 + rng.uniform(-0.05, 0.05, len(rho)))
    lam = p_inf[2] + kt[2] * prior
    p_true = project(rho)
    inc = project(rho * 1.05) - project(rho * 0.95)
    inc /= np.linalg.norm(inc, axis=0)
    n = _choose_steps(rng, len(xs), max_steps)
    at = rng.uniform(0, 1, len(xs)) * (n - 1)                           # the true match's step
    p_far = p_true - inc * at
    first = p_far - 2 * inc
    last = p_far + (n + 1) * inc
    lo, hi = np.minimum(first, last), np.maximum(first, last)
    inside = ((lo >= [[7], [7]]) & (hi <= [[w - 8], [h - 8]])).all(axis=0) & (lam > 0.7) & (lam < 1.4)
    sel = np.flatnonzero(inside)
    xs, ys, n = xs[sel], ys[sel], n[sel]
    epx, epy, lam = epx[sel].astype(f32), epy[sel].astype(f32), lam[sel].astype(f32)
    xf, yf = xs.astype(f32), ys.astype(f32)
    k = np.stack([map_interp_cache(kf_cache, xf + (f32(m) * epx) * lam, yf + (f32(m) * epy) * lam)
                  for m in (-2, -1, 0, 1, 2)], axis=1).astype(f32)
    d = [k[:, i + 1] - k[:, i] for i in range(4)]
    grad_along = (((d[3] * d[3] + d[2] * d[2]) + d[1] * d[1]) + d[0] * d[0]) / (lam * lam)
    jobs = np.zeros(len(xs), MAP_JOB)
    jobs["px"], jobs["py"] = p_far[0, sel], p_far[1, sel]
    jobs["sx"], jobs["sy"] = inc[0, sel], inc[1, sel]
    jobs["k"] = k
    jobs["n"] = n
    return ScanSet(jobs, xs, ys, epx, epy, lam, np.maximum(n - 2, 0.5).astype(f32),
                   grad_along.astype(f32),
                   gxa[ys, xs], gya[ys, xs], rho[sel].astype(f32), at[sel])


def rows_of_band(y: np.ndarray, height: int, compute_units: int) -> list[np.ndarray]:
    """Per compute unit, the indices of the elements whose pixel row is in its rows at depth 1."""
    band = bands(height, compute_units)
    out = []
    for c in range(compute_units):
        r0, r1 = band_rows(band, c, 1, height)
        out.append(np.flatnonzero((y >= r0) & (y < r1)))
    return out


# ---------------------------------------------------------------------------- assertions ----
def assert_same(actual: np.ndarray, expected: np.ndarray, what: str, limit: int = 6) -> None:
    """Structured arrays equal in length and in every field, floats bit for bit (NaN payloads
    and -0.0 included; tests/bitexact.py names the element, both values and their bits)."""
    assert len(actual) == len(expected), f"{what}: {len(actual)} elements, expected {len(expected)}"
    assert_bitexact(actual, expected, what, where=lambda i: f"element {i}", limit=limit)
