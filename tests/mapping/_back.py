"""Helpers of the back-end stage tests (integrate, fill, regularize, pack).

What lives here
---------------
* :func:`mapping_defines`, :func:`local_graph`: the -D options of a mapping program and the
  channel graph of one stage with the host standing in for its neighbours
  (host/mapping/graph.py ``stage_graph``).
* :func:`run_stage`: one stage kernel alone through its emulated FIFOs: each compute unit gets
  the rows of its band at the stage's input depth (host/mapping/layout.py), the outputs are
  drained per compute unit and the channel counters are checked (``Fifos.check``).
* :func:`realistic_obs`: a map_obs image for the conftest's keyframe: actions from the
  keypoint-check rules, random stereo codes, observed inverse depths near the truth.
* :func:`Patch`, :func:`place`: crafted 5x5 neighbourhoods written into a map_px image, so the
  window stages' branches are hit at known pixels.
* :func:`assert_px`: per-pixel comparison, bit for bit (kernels and references do the same
  float32 operations in the same order, FP_CONTRACT OFF), naming the pixel (y, x), both values
  and their bits.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pyopencl as cl

from lsdflow.channels import ChannelGraph
from lsdflow.mapping import codes as K
from lsdflow.mapping.graph import CHANNELS, stage_graph
from lsdflow.mapping.layout import band_rows, bands, rows_of
from lsdflow.mapping.params import MAPPING_PARAMS
from lsdflow.mapping.types import POINT, from_blocks, records_to_hyp, to_blocks
from lsdflow.reference.mapping.integrate import map_integrate

from bitexact import assert_bitexact

f32 = np.float32

#: channel -> element struct name (for from_blocks)
STRUCT = {name: struct for name, _, _, struct, _ in CHANNELS}


def mapping_defines(unroll: int, compute_units: int, **extra) -> dict:
    values = {"MAP_UNROLL": unroll, "MAP_CU": compute_units, **extra}
    return MAPPING_PARAMS.defines(MAPPING_PARAMS.resolve(values))


def local_graph(stage: str, compute_units: int, unroll: int) -> ChannelGraph:
    """The channels of ``stage``, the host at their other ends (the fast-part parameters do not
    touch the back end's channels)."""
    return stage_graph(stage, compute_units, unroll, 8, False)


@dataclass
class StageRun:
    """Per compute unit: the output rows [r0, r1) and their (r1 - r0, W) pixels, per channel."""

    rows: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    pixels: dict[str, list[np.ndarray]] = field(default_factory=dict)


def run_stage(runtime, launcher_cls, program, compute_units: int, unroll: int,
              inputs: Mapping[str, tuple[np.ndarray, int]], outputs: Mapping[str, int],
              args: Mapping[str, object], band: np.ndarray | None = None) -> StageRun:
    """Run one stage kernel alone.

    ``inputs``: channel -> ((H, W) per-pixel image, window depth); compute unit c gets the rows
    of its band at that depth, in blocks of ``unroll`` pixels. ``outputs``: channel -> depth of
    the rows it carries. ``args``: the ordinary kernel arguments other than ``bands``.
    """
    q = runtime.queue
    any_img = next(iter(inputs.values()))[0]
    h, w = any_img.shape
    band = bands(h, compute_units) if band is None else band
    depths = {**{name: depth for name, (_, depth) in inputs.items()}, **outputs}
    cap = {name: max(1, max((b - a) * w // unroll for a, b in
                            (band_rows(band, c, depth, h) for c in range(compute_units))))
           for name, depth in depths.items()}  # exactly one band's stream: more overflows
    graph = local_graph(launcher_cls.kernel_name, compute_units, unroll)
    fifos = graph.allocate(runtime.context, cap)
    launcher = launcher_cls(program, fifos)
    fifos.reset(q)
    for name, (img, depth) in inputs.items():
        per_cu = [to_blocks(rows_of(img, *band_rows(band, c, depth, h)), unroll)
                  for c in range(compute_units)]
        fifos.host_write(q, name, per_cu)
    bands_buf = cl.Buffer(runtime.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                          hostbuf=np.ascontiguousarray(band, np.int32))
    launcher(q, compute_units, bands=bands_buf, **args)
    drained = {name: fifos.host_read(q, name) for name in outputs}
    q.finish()
    fifos.fetch_status(q)
    fifos.check()  # every input block read, no overflow
    run = StageRun()
    for name, depth in outputs.items():
        run.rows[name], run.pixels[name] = [], []
        for c in range(compute_units):
            r0, r1 = band_rows(band, c, depth, h)
            px = from_blocks(drained[name][c], STRUCT[name], unroll)
            assert len(px) == (r1 - r0) * w, (f"{name}, compute unit {c}: {len(px)} pixels, "
                                              f"expected rows [{r0}, {r1}) = {(r1 - r0) * w}")
            run.rows[name].append((r0, r1))
            run.pixels[name].append(px.reshape(r1 - r0, w))
    return run


# ----------------------------------------------------------------------------- comparisons ----
def _leaves(dtype: np.dtype, prefix: str = "") -> list[str]:
    out = []
    for name in dtype.names:
        if dtype[name].names:
            out += _leaves(dtype[name], f"{prefix}{name}.")
        else:
            out.append(prefix + name)
    return out


def leaf(a: np.ndarray, path: str) -> np.ndarray:
    for part in path.split("."):
        a = a[part]
    return a


def assert_px(actual: np.ndarray, expected: np.ndarray, what: str, row0: int = 0) -> None:
    """(rows, W) structured arrays equal bit for bit in every field (tests/bitexact.py).

    The message names the pixel (y, x) (y offset by ``row0``), both values and their bits.
    """
    width = expected.shape[1] if expected.ndim == 2 else 1
    assert_bitexact(actual, expected, what,
                    where=lambda i: f"(y {row0 + i // width}, x {i % width})")


def compare_run(run: StageRun, channel: str, expected: np.ndarray, what: str) -> None:
    """Each compute unit's output rows against the same rows of the whole-image reference."""
    for c, ((r0, r1), px) in enumerate(zip(run.rows[channel], run.pixels[channel])):
        assert_px(px, expected[r0:r1], f"{what} (compute unit {c}, rows {r0}..{r1 - 1})", r0)


# ------------------------------------------------------------------------------ inputs ------
def true_idepth(pair) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(pair.kf_depth > 0, 1.0 / np.maximum(pair.kf_depth, 1e-6), 0).astype(f32)


def realistic_obs(pair, records: np.ndarray, u, seed: int = 0) -> np.ndarray:
    """(H, W) map_obs as map_depth would deliver it for this keyframe state.

    Actions follow the keypoint check's rules (border, gradient, blacklist, skip-good; 5 % of the
    rest skipped by tracking flags); create / update pixels draw a stereo code (EPL 25 %, OK 45 %,
    -1 10 %, -2 8 %, -3 8 %, -4 4 %); successes observe the true inverse depth with 2 % noise
    (10 % outliers by a factor 0.3..3), variance log-uniform in [1e-5, 0.4] (some above
    MAX_VAR), epipolar length uniform in [0.5, 30] px (30 % below 3 px); failures carry rho =
    var_obs = 0, scanned ones (-2, -3) a step count.
    """
    rng = np.random.default_rng(seed)
    h, w = records.shape
    hyp = records_to_hyp(records)
    mg = pair.maxgrad.astype(f32)
    valid = hyp["valid"] != 0
    y, x = np.mgrid[0:h, 0:w]
    border = (x < 3) | (x >= w - 3) | (y < 3) | (y >= h - 3)
    good = (hyp["next_stereo"].astype(np.int32) - int(u["ref_id"])) >= 1
    action = np.select(
        [border | (not u["observe"]), valid & (mg < 5), mg < 5, hyp["blacklisted"] < -1,
         valid & (not u["reactivated"]) & good, rng.random((h, w)) < 0.05, valid],
        [K.ACT_PASS, K.ACT_INVALIDATE, K.ACT_SKIP_GRAD, K.ACT_SKIP_BLACKLIST, K.ACT_SKIP_GOOD,
         K.ACT_SKIP_TRACKING, K.ACT_UPDATE], K.ACT_CREATE).astype(np.int32)
    stereo = (action == K.ACT_CREATE) | (action == K.ACT_UPDATE)
    code = rng.choice([K.CODE_EPL, K.CODE_OK, K.CODE_OOB, K.CODE_FAILED, K.CODE_NOT_FOUND,
                       K.CODE_ARITH], size=(h, w), p=[0.25, 0.45, 0.1, 0.08, 0.08, 0.04])
    code = np.where(stereo, code, K.CODE_NONE).astype(np.int32)
    ok = code == K.CODE_OK
    rho = true_idepth(pair) * (1 + rng.normal(0, 0.02, (h, w))).astype(f32)
    outlier = rng.random((h, w)) < 0.1
    rho = np.where(outlier, rho * rng.uniform(0.3, 3.0, (h, w)), rho).astype(f32)
    var_obs = (10.0 ** rng.uniform(-5, -0.4, (h, w))).astype(f32)
    epl = np.where(rng.random((h, w)) < 0.3, rng.uniform(0.5, 3.0, (h, w)),
                   rng.uniform(3.0, 30.0, (h, w))).astype(f32)
    scanned = ok | (code == K.CODE_FAILED) | (code == K.CODE_NOT_FOUND)
    obs = np.zeros((h, w), POINT["map_obs"])
    obs["h"] = hyp
    obs["maxgrad"] = mg
    obs["action"] = action
    obs["code"] = code
    obs["rho"] = np.where(ok, rho, 0)
    obs["var_obs"] = np.where(ok, var_obs, 0)
    obs["epl_length"] = np.where(stereo & (code != K.CODE_EPL), epl, 0)
    obs["steps"] = np.where(scanned, rng.integers(1, K.MAX_STEPS + 1, (h, w)), 0)
    return obs


@dataclass
class Patch:
    """A crafted neighbourhood: the centre's fields and valid neighbours (dy, dx, fields)."""

    y: int
    x: int
    centre: dict
    neighbours: Sequence[tuple[int, int, dict]] = ()
    clear: int = 4  #: half-size of the square cleared (invalid, maxgrad 0) around the centre


def _set(px: np.ndarray, y: int, x: int, fields: dict) -> None:
    for k, v in fields.items():
        if k in ("maxgrad", "steps"):
            px[k][y, x] = v
        else:
            px["h"][k][y, x] = v


def place(px: np.ndarray, patch: Patch) -> None:
    """Write ``patch`` into the (H, W) map_px image (clipped at the image border)."""
    h, w = px.shape
    y0, y1 = max(0, patch.y - patch.clear), min(h, patch.y + patch.clear + 1)
    x0, x1 = max(0, patch.x - patch.clear), min(w, patch.x + patch.clear + 1)
    px[y0:y1, x0:x1] = np.zeros((), POINT["map_px"])
    for dy, dx, fields in patch.neighbours:
        yy, xx = patch.y + dy, patch.x + dx
        assert 0 <= yy < h and 0 <= xx < w, f"patch neighbour ({yy}, {xx}) outside the image"
        _set(px, yy, xx, {"valid": 1, "validity": 10, "idepth": 0.5, "var": 0.01,
                          "sidepth": 0.5, "svar": 0.01, "maxgrad": 20.0, **fields})
    _set(px, patch.y, patch.x, patch.centre)


def ring(fields: dict | Sequence[dict], offsets=None) -> list[tuple[int, int, dict]]:
    """Neighbours on the 8 offsets of the 3x3 ring (or ``offsets``), one fields dict each or
    the same for all."""
    offsets = offsets or [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]
    if isinstance(fields, dict):
        fields = [fields] * len(offsets)
    return [(dy, dx, f) for (dy, dx), f in zip(offsets, fields)]


def realistic_px(pair, records: np.ndarray, u, seed: int = 3) -> np.ndarray:
    """(H, W) map_px as map_integrate delivers it for :func:`realistic_obs` (the reference)."""
    return map_integrate(realistic_obs(pair, records, u, seed), u)
