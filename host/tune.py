"""Design-point sweeps: ``lsdflow tune {tracking,mapping,all}`` (docs/tuning.md).

A sweep chooses, for one device and one input size, the parameter values of a pipeline's table
(host/tracking/params.py, host/mapping/params.py) that run a recorded workload fastest while
giving the right answer.

* **Search space** (:func:`search_space`): every parameter of the table with its allowed values,
  less what the input fixes (MAP_MAX_WIDTH: the row buffer must hold the image; MAP_UNROLL must
  divide the width; MAP_CU bands of at least 6 rows: :func:`image_rules`) and, unless
  ``precision="sweep"``, the fixed-point switch, held at the baseline's value (it changes the
  answer, not only the speed). A point is feasible when the table's own rules
  (``ParamTable.resolve``: ranges, TRACK_BANKS a multiple of TRACK_UNROLL, ...) and the image
  rules accept it (:func:`check_point`); the strategy proposes only from the space, and an
  infeasible proposal is rejected before anything is built.
* **Strategies**: Optuna's samplers (brute force, random, TPE, NSGA-II), driven through its
  ask-and-tell interface; no home-made optimiser.
* **Workload**: recorded once per sweep on the baseline point (what ``lsdflow bench`` would use
  on this device today: the matching tuning file, else the table defaults). Tracking: every LM
  pass (level, pose) of a depth-source tracking run over the sequence, grouped by frame
  (:class:`TrackingWorkload`). Mapping: every keyframe update of a ground-truth-pose mapping
  run, captured with :class:`lsdflow.replay.UpdateCapture` (:class:`MappingWorkload`).
* **Timing** (:meth:`Tuner.evaluate`): one untimed pass (PoCL compiles lazily per size; it also
  gives the outputs), then ``repeats`` passes in which every frame (update) is run by the
  candidate and by the baseline in turn, the order reversed every other pass, so the machine's
  drift falls on both alike. The objective is ``ratio``: the sum over the items of the
  candidate's per-item medians over the baseline's, measured in the same passes.
* **Answer check** (cheap by transitivity): the points that the design promises to give the same
  bits (compute units, unroll, banks, gather form, fused vs dataflow) are compared byte for byte
  with one *anchor* point per precision (the baseline with that fixed-point setting) on the whole
  workload, and each anchor is compared once with the NumPy reference on the first
  ``check_items`` items. Mapping: records, tracking depth, variance and statistics bit for bit.
  Tracking: per-keypoint flags and the three counts bit for bit; the float sums within the
  float32 bound of the reference (``(n_blk + unroll + 2) u sum|x|``, tests/tracking/conftest.py),
  since the bank and compute-unit split changes their summation order by design. A fixed-point
  point is checked against the reference run in fixed point. A point that fails is recorded as
  failed and never chosen.
* **Cache** (JSON lines, one per finished point, keyed by the sweep's context and the point):
  ``--resume`` reads it back and does not run those points again.

Results: JSON (``points``, ``best``), CSV and a PNG of every point, and the best point as a
tuning file keyed by the device fingerprint (lsdflow.fingerprint) and the image size, which
``lsdflow run`` / ``bench`` then pick up (:func:`lsdflow.params.find_tuning`).
"""
from __future__ import annotations

import csv
import hashlib
import io as _io
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import InputError, LsdflowError, ParamError
from .stats import percentiles

PIPELINES = ("tracking", "mapping", "sim3")
STRATEGIES = ("brute", "random", "tpe", "nsga2")
RESULTS_FORMAT = "lsdflow-tune-results"
#: float32 unit roundoff
U32 = 2.0 ** -24


def table_of(pipeline: str):
    if pipeline == "tracking":
        from .tracking.params import TRACKING_PARAMS
        return TRACKING_PARAMS
    if pipeline == "mapping":
        from .mapping.params import MAPPING_PARAMS
        return MAPPING_PARAMS
    if pipeline == "sim3":
        from .sim3.params import SIM3_PARAMS
        return SIM3_PARAMS
    raise ParamError(f"unknown pipeline {pipeline!r}; known: {', '.join(PIPELINES)}")


#: the fixed-point switch of each pipeline (changes the answer: see --precision)
FIXED_POINT = {"tracking": "TRACK_FIXED_POINT", "mapping": "MAP_FIXED_POINT",
               "sim3": "SIM3_FIXED_POINT"}


# ------------------------------------------------------------------------- search space ----
def image_rules(pipeline: str, width: int, height: int) -> list[Callable[[dict], str | None]]:
    """Rules the input size adds to the table's own (mirrors MappingPipeline's checks)."""
    if pipeline != "mapping":
        return []
    from .mapping import layout

    def unroll_divides_width(v):
        if width % int(v["MAP_UNROLL"]):
            return f"image width {width} is not a multiple of MAP_UNROLL={v['MAP_UNROLL']}"
        return None

    def row_buffer_holds_width(v):
        if width > int(v["MAP_MAX_WIDTH"]):
            return f"image width {width} exceeds MAP_MAX_WIDTH={v['MAP_MAX_WIDTH']}"
        return None

    def bands_of_six_rows(v):
        try:
            layout.bands(height, int(v["MAP_CU"]))
        except ValueError as exc:
            return str(exc)
        return None

    return [unroll_divides_width, row_buffer_holds_width, bands_of_six_rows]


def check_point(pipeline: str, values: Mapping[str, Any], width: int, height: int) -> str | None:
    """None if ``values`` (a full point) is feasible, else why not."""
    table = table_of(pipeline)
    try:
        resolved = table.resolve(values, source="point")
    except ParamError as exc:
        return str(exc)
    for rule in image_rules(pipeline, width, height):
        msg = rule(resolved)
        if msg:
            return msg
    return None


def search_space(pipeline: str, width: int, height: int, baseline: Mapping[str, Any],
                 precision: str = "keep", restrict: Mapping[str, tuple] | None = None
                 ) -> tuple[dict[str, tuple], dict[str, Any]]:
    """(swept: {name: allowed values}, fixed: {name: value}) for one sweep.

    Fixed: MAP_MAX_WIDTH (the baseline's value if it holds the image, else the smallest allowed
    value that does: the row buffer's length only has to hold the image), the fixed-point switch
    unless ``precision == "sweep"``, and every parameter ``restrict`` narrows to one value.
    ``restrict`` ({name: values}, from ``--space NAME=V1,V2``) narrows a parameter's values;
    each must be allowed by the table.
    """
    table = table_of(pipeline)
    if precision not in ("keep", "sweep"):
        raise ParamError(f"--precision must be keep or sweep, not {precision!r}")
    restrict = dict(restrict or {})
    for name, vals in restrict.items():
        if name not in table.params:
            raise ParamError(f"--space: unknown {pipeline} parameter {name!r}; known: "
                             f"{', '.join(table.params)}")
        restrict[name] = tuple(table.params[name].check(v, f"--space {name}") for v in vals)
    swept, fixed = {}, {}
    for p in table:
        choices = restrict.get(p.name, p.choices)
        if p.name == "MAP_MAX_WIDTH" and p.name not in restrict:
            base = int(baseline.get(p.name, p.default))
            fixed[p.name] = base if base >= width else min(c for c in p.choices if c >= width)
            continue
        if p.name == FIXED_POINT.get(pipeline) and precision == "keep" and p.name not in restrict:
            fixed[p.name] = baseline.get(p.name, p.default)
            continue
        if len(choices) == 1:
            fixed[p.name] = choices[0]
        else:
            swept[p.name] = tuple(choices)
    return swept, fixed


def enumerate_space(pipeline: str, swept: Mapping[str, tuple], fixed: Mapping[str, Any],
                    width: int, height: int) -> list[dict]:
    """Every feasible point of the space, in product order."""
    names = list(swept)
    out = []
    for combo in itertools.product(*(swept[n] for n in names)):
        v = dict(fixed)
        v.update(zip(names, combo))
        if check_point(pipeline, v, width, height) is None:
            out.append(table_of(pipeline).resolve(v))
    return out


def point_key(values: Mapping[str, Any]) -> str:
    return json.dumps({k: values[k] for k in sorted(values)}, sort_keys=True)


def parse_space(items: list[str]) -> dict[str, tuple]:
    """``NAME=V1,V2,...`` strings -> {NAME: (V1, V2, ...)} (values checked later)."""
    out = {}
    for item in items:
        name, eq, vals = item.partition("=")
        if not eq or not name.strip() or not vals.strip():
            raise ParamError(f"--space expects NAME=V1,V2,..., got {item!r}")
        out[name.strip()] = tuple(v.strip() for v in vals.split(",") if v.strip())
    return out


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------- workloads ----
class _PassRecorder:
    """Evaluator wrapper that records every pass (level, R, t) the tracker asks for."""

    def __init__(self, ev):
        self.ev = ev
        self.passes: list[tuple[int, np.ndarray, np.ndarray]] = []

    def evaluate(self, level, R, t):
        self.passes.append((int(level), np.array(R, np.float32), np.array(t, np.float32)))
        return self.ev.evaluate(level, R, t)

    def good_flags(self, level):
        return self.ev.good_flags(level)

    def level_size(self, level):
        return self.ev.level_size(level)


class TrackingWorkload:
    """Every LM pass of a depth-source tracking run, grouped by frame (one item per frame).

    Recorded on the baseline point; replayed on a candidate with keyframe references laid out for
    its compute units and unroll (built from the same level-0 inverse depth) and the same frame
    pyramids, so every point evaluates exactly the same (level, pose) passes.
    """

    pipeline = "tracking"

    def __init__(self, rt, seq, frames: list, baseline: dict, check_items: int):
        from .pyramid import FramePyramid
        from .system import build_system
        from .tracker import SE3Tracker

        self.rt = rt
        self.camera = seq.camera
        log: list = []

        class Recording(SE3Tracker):
            def track(self, ev, T_init):
                rec = _PassRecorder(ev)
                out = super().track(rec, T_init)
                log.append((ev.reference, ev.frame, rec.passes))
                return out

        system = build_system(rt, seq.camera, depth_source="dataset", tracking_params=baseline)
        system.tracker = Recording()
        images = {}
        for f in frames:
            images[f.index] = f.image
            system.process(f)
        system.close()  # joins its back-end thread (one left running aborts the process at exit)
        self.keyframes: list = []       # unique TrackingReference objects of the run
        self.items: list[tuple[int, Any, list]] = []   # (keyframe index, pyramid, passes)
        kf_ids: dict[int, int] = {}
        for ref, pyr, passes in log:
            if not passes:
                continue
            if id(ref) not in kf_ids:
                kf_ids[id(ref)] = len(self.keyframes)
                self.keyframes.append(ref)
            # both pixel formats: a candidate may use the other one
            if not pyr.fixed_point:
                pyr = FramePyramid(rt, seq.camera, fixed_point=True).load(pyr._u8_host)
            self.items.append((kf_ids[id(ref)], pyr, passes))
        if not self.items:
            raise InputError("the tracking run tracked no frame: nothing to time (more --frames?)")
        self.check_items = max(1, min(int(check_items), len(self.items)))
        self._refs: dict[tuple[int, int], list] = {}
        self._reference: dict[int, list] = {}

    def __len__(self) -> int:
        return len(self.items)

    @property
    def passes(self) -> int:
        return sum(len(p) for _, _, p in self.items)

    def describe(self) -> dict:
        return {"frames": len(self.items), "passes": self.passes, "keyframes": len(self.keyframes)}

    def _references(self, cu: int, unroll: int) -> list:
        from .pyramid import TrackingReference

        key = (cu, unroll)
        if key not in self._refs:
            self._refs[key] = [TrackingReference(self.rt, r.pyramid, r.idepth0_host, r.var0_host,
                                                 cu, unroll) for r in self.keyframes]
        return self._refs[key]

    def prepare(self, params: dict):
        from .tracking.pipeline import TrackingPipeline

        pipe = TrackingPipeline(self.rt, params)
        return pipe, self._references(pipe.compute_units, pipe.unroll)

    def run(self, handle, k: int) -> float:
        pipe, refs = handle
        kf, pyr, passes = self.items[k]
        ref, fp = refs[kf], pipe.fixed_point
        t0 = time.perf_counter()
        for level, R, t in passes:
            pipe.evaluate(ref.level(level), pyr.tracking_frame(level, fp), pyr.cameras[level], R, t)
        return (time.perf_counter() - t0) * 1e3

    def outputs(self, handle, k: int) -> tuple[str, Any]:
        """(digest of what must be bit-exact across points, raw outputs for the check)."""
        from .tracking.types import NSUM

        pipe, refs = handle
        kf, pyr, passes = self.items[k]
        ref, fp = refs[kf], pipe.fixed_point
        flags, totals = [], []
        for level, R, t in passes:
            pipe.evaluate(ref.level(level), pyr.tracking_frame(level, fp), pyr.cameras[level], R, t)
            per_cu = pipe.result_host.reshape(pipe.compute_units, NSUM).astype(np.float64)
            total = per_cu[0].copy()
            for c in range(1, pipe.compute_units):
                total = total + per_cu[c]
            flags.append(pipe.last_flags())
            totals.append(total)
        counts = np.stack([s[29:32] for s in totals])
        digest = _digest(np.concatenate(flags), counts)
        raw = {"flags": flags, "sums": totals} if k < self.check_items else None
        return digest, raw

    def reference(self, fixed_point: bool) -> list:
        """Per check item, per pass: (sums float64, flags, scales) of the NumPy reference."""
        from .reference.tracking import track_interp, track_project, track_read, track_residual
        from .reference.tracking.accumulate import track_accumulate, track_jacobian
        from .tracker import ReferenceEvaluator
        from .tracking.types import NSUM, TRIU

        fp = bool(fixed_point)
        if fp in self._reference:
            return self._reference[fp]
        refs = self._references(1, 1)
        out = []
        for k in range(self.check_items):
            kf, pyr, passes = self.items[k]
            host = ReferenceEvaluator.from_device(refs[kf], pyr, fp)
            per_pass = []
            for level, R, t in passes:
                xyzd, iv = host.keypoints[level]
                points, attrs = track_read(xyzd, iv)
                uv, warped = track_project(points, R, t, host.cameras[level])
                samples = track_interp(host.frames[level], uv, fp)
                terms = track_residual(attrs, warped, samples, R, t, host.cameras[level])
                sums, flags = track_accumulate(terms)
                # sum over in-bounds points of |each summand| (tests/tracking/conftest.sum_scales)
                tt = terms[(terms["flags"] & 1) != 0]
                with np.errstate(all="ignore"):
                    J = np.abs(track_jacobian(tt).astype(np.float64))
                w = np.abs(tt["w"].astype(np.float64))
                r = np.abs(tt["r"].astype(np.float64))
                scales = np.zeros(NSUM)
                for i, (a, b) in enumerate(TRIU):
                    scales[i] = np.sum(w * J[:, a] * J[:, b])
                scales[21:27] = (w * r) @ J
                scales[27] = np.sum(w * r * r)
                scales[28] = np.sum(np.abs(tt["usage"].astype(np.float64)))
                per_pass.append((sums, flags, scales, len(xyzd)))
            out.append(per_pass)
        self._reference[fp] = out
        return out

    def check_against_reference(self, params: dict, raw: list, fixed_point: bool,
                                flags_too: bool) -> str | None:
        """None if the raw outputs of the check items agree with the reference, else why not.
        ``flags_too``: also the flags and counts bit for bit (the anchor's check)."""
        from .tracking.pipeline import blocks_per_cu

        cu, unroll = int(params["TRACK_CU"]), int(params["TRACK_UNROLL"])
        ref = self.reference(fixed_point)
        for k, per_pass in enumerate(ref):
            got = raw[k]
            for j, (sums, flags, scales, n) in enumerate(per_pass):
                s = got["sums"][j]
                if flags_too:
                    if got["flags"][j].tobytes() != flags.tobytes():
                        bad = int(np.count_nonzero(got["flags"][j] != flags))
                        return f"frame {k} pass {j}: {bad} keypoint flags differ from the reference"
                    if not np.array_equal(s[29:32], sums[29:32]):
                        return f"frame {k} pass {j}: counts {s[29:32]} != reference {sums[29:32]}"
                tol = (blocks_per_cu(n, cu, unroll) + unroll + 2) * U32 * scales[:29]
                err = np.abs(s[:29] - sums[:29])
                if not np.all(err <= tol):
                    i = int(np.argmax(err - tol))
                    return (f"frame {k} pass {j}: sum {i} = {s[i]!r} is {err[i]:.3g} from the "
                            f"reference {sums[i]!r} (bound {tol[i]:.3g})")
        return None

    def accuracy(self, raw: list) -> dict:
        """Distance of a point's outputs from the float reference on the check items: the
        relative error of the 27 system sums (median over passes) and the share of keypoint
        flags that differ."""
        ref = self.reference(False)
        rel, diff, total = [], 0, 0
        for k, per_pass in enumerate(ref):
            for j, (sums, flags, _, _) in enumerate(per_pass):
                s = raw[k]["sums"][j]
                rel.append(float(np.linalg.norm(s[:27] - sums[:27]) /
                                 max(np.linalg.norm(sums[:27]), 1e-300)))
                diff += int(np.count_nonzero(raw[k]["flags"][j] != flags))
                total += len(flags)
        return {"sum_rel_err": float(np.median(rel)) if rel else None,
                "flags_differing": diff / max(total, 1)}


class MappingWorkload:
    """Every keyframe update of a ground-truth-pose mapping run (one item per update).

    The caches are captured in the baseline's pixel format; a candidate with the other
    MAP_FIXED_POINT gets them converted exactly (level-0 pixels are whole grey levels, so
    Q8.8 = 256 x value), so every point runs the very same updates.
    """

    pipeline = "mapping"

    def __init__(self, rt, seq, frames: list, baseline: dict, check_items: int,
                 tracking_params: dict | None = None, groundtruth=None):
        from .replay import UpdateCapture
        from .system import build_system

        self.rt = rt
        self.camera = seq.camera
        capture = UpdateCapture()
        system = build_system(rt, seq.camera, "groundtruth", tracking_params=tracking_params,
                              mapping_params=baseline, groundtruth=groundtruth,
                              map_observer=capture)
        for f in frames:
            system.process(f)
        self.updates = list(capture.updates)
        if not self.updates:
            raise InputError("the mapping run made no keyframe update: nothing to time (more "
                             "--frames?)")
        self.band = system.depth.pipe.band
        self.check_items = max(1, min(int(check_items), len(self.updates)))
        self._caches: dict[tuple[int, bool], tuple] = {}
        self._reference: dict[bool, list] = {}
        self._inputs = None

    def __len__(self) -> int:
        return len(self.updates)

    def describe(self) -> dict:
        return {"updates": len(self.updates)}

    def caches(self, k: int, fixed_point: bool) -> tuple[np.ndarray, np.ndarray]:
        key = (k, bool(fixed_point))
        if key not in self._caches:
            u = self.updates[k]
            out = []
            for c in (u.kf_cache, u.ref_cache):
                c = np.asarray(c)
                if fixed_point and c.dtype != np.uint16:
                    q = np.asarray(c, np.float64) * 256.0
                    if not np.array_equal(q, np.round(q)) or q.min() < 0 or q.max() > 65535:
                        raise InputError("the captured float cache is not exactly Q8.8")
                    c = q.astype(np.uint16)
                elif not fixed_point and c.dtype == np.uint16:
                    c = (c.astype(np.float32) / np.float32(256.0)).astype(np.float32)
                out.append(np.ascontiguousarray(c))
            self._caches[key] = tuple(out)
        return self._caches[key]

    def _args(self, pipe, k: int):
        from .replay import CapturedInputs

        if self._inputs is None:
            self._inputs = CapturedInputs(self.rt)
        u = self.updates[k]
        kfc, refc = self.caches(k, pipe.fixed_point)
        return self._inputs.args((u.records, u.kf_image, kfc, refc, u.flags, u.update))

    def prepare(self, params: dict):
        from .mapping.pipeline import MappingPipeline

        return MappingPipeline(self.rt, self.camera, params)

    def run(self, pipe, k: int) -> float:
        return float(pipe.update(*self._args(pipe, k)).ms)

    def outputs(self, pipe, k: int) -> tuple[str, Any]:
        args = self._args(pipe, k)
        res = pipe.update(*args)
        records = pipe.read_records(args[1])
        d, var = pipe.read_depth()
        digest = _digest(records, d, var, res.stats, res.fstats)
        raw = None
        if k < self.check_items:
            raw = {"records": records.copy(), "idepth": np.array(d), "var": np.array(var),
                   "stats": np.array(res.stats), "fstats": np.array(res.fstats)}
        return digest, raw

    def reference(self, fixed_point: bool) -> list:
        from .reference.mapping import update as reference_update

        fp = bool(fixed_point)
        if fp not in self._reference:
            out = []
            for k in range(self.check_items):
                u = self.updates[k]
                kfc, refc = self.caches(k, fp)
                out.append(reference_update(u.records, u.kf_image, kfc, refc, u.flags, u.update,
                                            self.band))
            self._reference[fp] = out
        return self._reference[fp]

    def check_against_reference(self, params: dict, raw: list, fixed_point: bool,
                                flags_too: bool = True) -> str | None:
        from .mapping.layout import sum_rows

        for k, want in enumerate(self.reference(fixed_point)):
            got = raw[k]
            if got["records"].reshape(-1).tobytes() != np.ascontiguousarray(
                    want["records"]).reshape(-1).tobytes():
                return f"update {k}: the records differ from the reference"
            for name, ref_name in (("idepth", "depth_idepth"), ("var", "depth_var")):
                a = np.ascontiguousarray(got[name], np.float32).reshape(-1)
                b = np.ascontiguousarray(want[ref_name], np.float32).reshape(-1)
                if a.view(np.uint32).tobytes() != b.view(np.uint32).tobytes():
                    return f"update {k}: the tracking {name} differs from the reference"
            stats = want["stats"].astype(np.int64).sum(axis=0)
            if not np.array_equal(got["stats"].astype(np.int64), stats):
                return f"update {k}: the statistics differ from the reference"
            fst = np.ascontiguousarray(sum_rows(want["fstats"]), np.float32)
            if np.ascontiguousarray(got["fstats"], np.float32).tobytes() != fst.tobytes():
                return f"update {k}: the float statistics differ from the reference"
        return None

    def accuracy(self, raw: list) -> dict:
        """Distance from the float reference on the check items: median relative inverse-depth
        error over pixels valid in both, and the share of pixels whose validity differs."""
        ref = self.reference(False)
        rel, flips, total = [], 0, 0
        for k, want in enumerate(ref):
            a = np.asarray(raw[k]["idepth"], np.float64).reshape(-1)
            b = np.asarray(want["depth_idepth"], np.float64).reshape(-1)
            va, vb = np.isfinite(a) & (a > 0), np.isfinite(b) & (b > 0)
            both = va & vb
            if both.any():
                rel.append(np.abs(a[both] - b[both]) / b[both])
            flips += int(np.count_nonzero(va != vb))
            total += a.size
        rel_all = np.concatenate(rel) if rel else np.zeros(0)
        return {"idepth_rel_err_median": float(np.median(rel_all)) if rel_all.size else None,
                "idepth_rel_err_p90": float(np.percentile(rel_all, 90)) if rel_all.size else None,
                "validity_differing": flips / max(total, 1)}


class _Sim3PassRecorder:
    """Sim(3) evaluator wrapper that records every pass (level, R, t, s)."""

    def __init__(self, ev):
        self.ev = ev
        self.passes: list[tuple] = []

    def evaluate(self, level, R, t, s):
        self.passes.append((int(level), np.array(R, np.float64), np.array(t, np.float64),
                            float(s)))
        return self.ev.evaluate(level, R, t, s)

    def level_size(self, level):
        return self.ev.level_size(level)


class Sim3Workload:
    """Sim(3) alignments of keyframe pairs (one item per pair).

    Keyframes are made from the sequence's depth images every ``gap`` frames and each is aligned
    with the next from the identity, as the back end's constraint search aligns keyframes
    (lsdflow.sim3.align.align_sim3); every LM pass is recorded on the baseline and replayed on a
    candidate. The NumPy reference reproduces the kernel's banked float32 sums for any compute
    units, unroll and banks (lsdflow.reference.sim3), so on the check items every point's
    per-compute-unit sums and flags are held to it bit for bit, besides the flags and counts
    against the anchor on every item.
    """

    pipeline = "sim3"

    def __init__(self, rt, seq, frames: list, baseline: dict, check_items: int, gap: int = 3):
        from .lie import Sim3
        from .pyramid import FramePyramid, TrackingReference
        from .sim3.align import Sim3DeviceEvaluator, align_sim3
        from .sim3.pipeline import Sim3Pipeline

        self.rt = rt
        with_depth = [f for f in frames if f.depth is not None and np.any(f.depth > 0)]
        chosen = with_depth[::max(1, gap)]
        if len(chosen) < 2:
            raise InputError("the Sim(3) sweep needs at least two frames with depth images "
                             f"{gap} frames apart (more --frames?)")
        self.refs = []
        for f in chosen:
            pyr = FramePyramid(rt, seq.camera, fixed_point=True).load(f.image)
            self.refs.append(TrackingReference.from_depth(rt, pyr, f.depth, 1, 1))
        pipe = Sim3Pipeline(rt, baseline)
        self.items: list[tuple[int, int, list]] = []
        for a in range(len(self.refs) - 1):
            rec = _Sim3PassRecorder(Sim3DeviceEvaluator(pipe, self.refs[a], self.refs[a + 1]))
            align_sim3(rt, self.refs[a], self.refs[a + 1], Sim3(), pipeline=pipe, evaluator=rec)
            if rec.passes:
                self.items.append((a, a + 1, rec.passes))
        if not self.items:
            raise InputError("no Sim(3) alignment ran: nothing to time")
        self.check_items = max(1, min(int(check_items), len(self.items)))
        self._host: dict = {}

    def __len__(self) -> int:
        return len(self.items)

    def describe(self) -> dict:
        return {"pairs": len(self.items), "passes": sum(len(p) for _, _, p in self.items)}

    def prepare(self, params: dict):
        from .sim3.pipeline import Sim3Pipeline

        return Sim3Pipeline(self.rt, params)

    def _passes(self, pipe, k: int):
        from .sim3.align import sim3_keypoints, sim3_target

        a, b, passes = self.items[k]
        for level, R, t, s in passes:
            yield pipe.evaluate(sim3_keypoints(self.refs[a], pipe, level),
                                sim3_target(self.refs[b], pipe.fixed_point, level), R, t, s)

    def run(self, pipe, k: int) -> float:
        t0 = time.perf_counter()
        for _ in self._passes(pipe, k):
            pass
        return (time.perf_counter() - t0) * 1e3

    def outputs(self, pipe, k: int) -> tuple[str, Any]:
        from .sim3.types import BAD, GOOD, N_D, N_P

        flags, per_cu = [], []
        for _ in self._passes(pipe, k):
            flags.append(pipe.last_flags())
            per_cu.append(pipe.result_host.reshape(pipe.compute_units, pipe.nsum).copy())
        counts = np.stack([p.astype(np.float64).sum(axis=0)[[GOOD, BAD, N_P, N_D]]
                           for p in per_cu])
        digest = _digest(np.concatenate(flags), counts)
        return digest, ({"flags": flags, "per_cu": per_cu} if k < self.check_items else None)

    def _host_level(self, a: int, b: int, level: int, fp: bool):
        from .sim3.align import host_keypoints

        key = (a, b, level, fp)
        if key not in self._host:
            ra, rb = self.refs[a], self.refs[b]
            xyzd, iv, grad = host_keypoints(ra, level)
            frame = rb.pyramid.host_fixed(level) if fp else rb.pyramid.host_image(level)
            idepth = rb.pyramid.to_host(rb.idepth[level], level)
            var = rb.pyramid.to_host(rb.var[level], level)
            self._host[key] = (xyzd, iv, grad, frame, idepth, var, rb.cameras[level])
        return self._host[key]

    def _reference(self, k: int, fp: bool, cu: int, unroll: int, banks: int) -> list:
        from .reference.sim3 import evaluate as ref_evaluate
        from .sim3.pipeline import Sim3Pipeline
        from .tracking.pipeline import blocks_per_cu

        a, b, passes = self.items[k]
        out = []
        for level, R, t, s in passes:
            xyzd, iv, grad, frame, idepth, var, cam = self._host_level(a, b, level, fp)
            n = len(xyzd)
            slots = cu * blocks_per_cu(n, cu, unroll) * unroll

            def pad(x):
                y = np.zeros((slots, x.shape[1]), np.float32)
                y[:n] = x
                return y

            sR, t32, Q = Sim3Pipeline.kernel_pose(R, t, s)
            sums, flags = ref_evaluate(pad(xyzd), pad(iv), pad(grad), frame, idepth, var, sR, t32,
                                       Q, cam, fp, cu, unroll, banks)
            out.append((sums, flags[:n]))
        return out

    def check_against_reference(self, params: dict, raw: list, fixed_point: bool,
                                flags_too: bool = True) -> str | None:
        cu, unroll, banks = (int(params[f"SIM3_{n}"]) for n in ("CU", "UNROLL", "BANKS"))
        for k in range(self.check_items):
            for j, (sums, flags) in enumerate(self._reference(k, bool(fixed_point), cu, unroll,
                                                              banks)):
                if raw[k]["flags"][j].tobytes() != np.ascontiguousarray(flags, np.uint8).tobytes():
                    return f"pair {k} pass {j}: the flags differ from the reference"
                got = np.ascontiguousarray(raw[k]["per_cu"][j], np.float32)
                if got.tobytes() != np.ascontiguousarray(sums, np.float32).tobytes():
                    return f"pair {k} pass {j}: the per-compute-unit sums differ from the reference"
        return None

    def accuracy(self, raw: list) -> dict:
        """Relative error of the 7x7 system's sums against the float reference (one lane, one
        bank: the summation order of the point differs), median over the check passes."""
        rel = []
        for k in range(self.check_items):
            for j, (sums, _) in enumerate(self._reference(k, False, 1, 1, 1)):
                want = np.asarray(sums, np.float64).sum(axis=0)[:35]
                got = np.asarray(raw[k]["per_cu"][j], np.float64).sum(axis=0)[:35]
                rel.append(float(np.linalg.norm(got - want) / max(np.linalg.norm(want), 1e-300)))
        return {"sum_rel_err": float(np.median(rel)) if rel else None}


# -------------------------------------------------------------------------------- tuner ----
class Tuner:
    """Times and checks points of one pipeline on one workload against one baseline."""

    def __init__(self, workload, baseline: dict, repeats: int = 3, accuracy: bool = False):
        """``accuracy``: measure every point's distance from the float reference (the fixed-point
        points' too, which costs a float reference run; float points always get it)."""
        self.w = workload
        self.want_accuracy = bool(accuracy)
        self.pipeline = workload.pipeline
        self.table = table_of(self.pipeline)
        self.baseline = self.table.resolve(baseline)
        self.repeats = max(1, int(repeats))
        self.fp_name = FIXED_POINT[self.pipeline]
        self._base_handle = None
        self._base_warm = False
        self._anchors: dict[int, dict] = {}

    def _run_untimed(self, handle) -> tuple[list[str], list]:
        digests, raws = [], []
        for k in range(len(self.w)):
            d, raw = self.w.outputs(handle, k)
            digests.append(d)
            if raw is not None:
                raws.append(raw)
        return digests, raws

    def anchor(self, fixed_point: int) -> dict:
        """The point every point of this precision is compared with, checked once against the
        NumPy reference: {params, digests, raw, check (None: passed, else why not)}."""
        fixed_point = int(fixed_point)
        if fixed_point not in self._anchors:
            params = dict(self.baseline)
            params[self.fp_name] = fixed_point
            params = self.table.resolve(params)
            handle = self.w.prepare(params)
            digests, raws = self._run_untimed(handle)
            msg = self.w.check_against_reference(params, raws, bool(fixed_point), flags_too=True)
            self._anchors[fixed_point] = {"params": params, "digests": digests, "raw": raws,
                                          "check": msg}
        return self._anchors[fixed_point]

    def evaluate(self, params: Mapping[str, Any]) -> dict:
        """Build, check and time one point; never raises for a point's own failure."""
        values = self.table.resolve(params)
        out: dict[str, Any] = {"params": values, "status": "error", "check": None,
                               "error": None, "build_s": None}
        try:
            fp = int(values[self.fp_name])
            anchor = self.anchor(fp)
            t0 = time.perf_counter()
            handle = self.w.prepare(values)
            out["build_s"] = time.perf_counter() - t0
            if self._base_handle is None:
                self._base_handle = self.w.prepare(self.baseline)
            base = self._base_handle
            digests, raws = self._run_untimed(handle)
            if not self._base_warm:  # PoCL compiles per size on first use: not in the timing
                self._run_untimed(base)
                self._base_warm = True
            # the answer check: bit-exact with the anchor of this precision on every item, the
            # anchor itself against the reference, the sums within the reference's bound
            check = None
            if anchor["check"] is not None:
                check = f"the {'fixed-point' if fp else 'float'} anchor fails: {anchor['check']}"
            else:
                bad = [k for k, (a, b) in enumerate(zip(digests, anchor["digests"])) if a != b]
                if bad:
                    check = (f"{len(bad)} of {len(digests)} items differ from the anchor "
                             f"(first: item {bad[0]})")
                else:
                    check = self.w.check_against_reference(values, raws, bool(fp), flags_too=False)
            out["check"] = "passed" if check is None else f"failed: {check}"
            acc = None
            if self.want_accuracy or not fp:
                try:
                    acc = self.w.accuracy(raws)
                except Exception:  # noqa: BLE001 (accuracy is information only)
                    acc = None
            out["accuracy"] = acc
            times_c = [[] for _ in range(len(self.w))]
            times_b = [[] for _ in range(len(self.w))]
            for r in range(self.repeats):
                order = [(handle, times_c), (base, times_b)]
                if r % 2:
                    order.reverse()
                for k in range(len(self.w)):
                    for h, store in order:
                        store[k].append(self.w.run(h, k))
            med_c = [float(np.median(t)) for t in times_c]
            med_b = [float(np.median(t)) for t in times_b]
            pc, pb = percentiles(med_c), percentiles(med_b)
            out.update(median_ms=pc["median"], p95_ms=pc["p95"], p99_ms=pc["p99"],
                       baseline_median_ms=pb["median"],
                       ratio=float(np.sum(med_c) / np.sum(med_b)),
                       status="ok" if check is None else "failed")
        except (LsdflowError, RuntimeError, ValueError, Exception) as exc:  # noqa: BLE001
            out["status"] = "error"
            out["error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        return out


# -------------------------------------------------------------------- worker (Ray or not) ----
def _frames_of(config: dict):
    from .bench import default_bench_sequence
    from .datasets import open_sequence

    n = int(config["frames"]) + 1
    path = config.get("sequence") or default_bench_sequence(n)
    seq = open_sequence(path, calib=config.get("calib"), camera=config.get("camera"),
                        max_frames=config.get("max_frames") or n)
    return path, seq, [seq[i] for i in range(min(n, len(seq)))]


def kernel_hash(pipeline: str) -> str:
    """Hash of the kernel sources a pipeline builds from (a cache from other kernels is stale)."""
    from .resources import kernel_dir

    h = hashlib.sha256()
    root = kernel_dir()
    for sub in (pipeline, "common"):
        for f in sorted((root / sub).glob("*")):
            if f.suffix in (".cl", ".h"):
                h.update(f.name.encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:12]


class SweepWorker:
    """Everything that runs on the device: opens the sequence, records the workload on the
    baseline point and evaluates points. The same class runs in-process and as a Ray actor."""

    def __init__(self, config: dict):
        from .fingerprint import device_fingerprint, fingerprint_id
        from .mapping.params import MAPPING_PARAMS
        from .opencl import default_runtime
        from .params import resolve_params
        from .tracking.params import TRACKING_PARAMS

        self.config = dict(config)
        pipeline = config["pipeline"]
        path, seq, frames = _frames_of(config)
        rt = default_runtime(config.get("device"), "mapping" if pipeline == "mapping" else "tracking")
        self.rt = rt
        size = (seq.camera.width, seq.camera.height)
        used: dict = {}
        fp = device_fingerprint(rt.device)
        folder = config.get("tuning_dir")
        tparams = resolve_params(TRACKING_PARAMS, config.get("tuning"), config.get("param") or [],
                                 rt.name, "--param", fp, size, folder, used)
        if pipeline == "tracking":
            baseline = tparams
        else:
            baseline = resolve_params(MAPPING_PARAMS, config.get("map_tuning"),
                                      config.get("map_param") or [], rt.name, "--map-param", fp,
                                      size, folder, used)
        check_items = int(config.get("check_items", 2 if pipeline == "mapping" else 3))
        if pipeline == "tracking":
            workload = TrackingWorkload(rt, seq, frames, baseline, check_items)
        elif pipeline == "mapping":
            from .datasets.groundtruth import groundtruth_matrices

            gt = groundtruth_matrices(seq, str(path))
            workload = MappingWorkload(rt, seq, frames, baseline, check_items, tparams, gt)
        else:
            from .sim3.params import SIM3_PARAMS

            baseline = resolve_params(SIM3_PARAMS, config.get("sim3_tuning"),
                                      config.get("sim3_param") or [], rt.name, "--sim3-param",
                                      fp, size, folder, used)
            workload = Sim3Workload(rt, seq, frames, baseline, check_items)
        self.tuner = Tuner(workload, baseline, int(config.get("repeats", 3)),
                           accuracy=config.get("precision") == "sweep")
        self.info = {"pipeline": pipeline, "device": rt.name, "fingerprint": fp,
                     "fingerprint_id": fingerprint_id(fp), "width": size[0], "height": size[1],
                     "sequence": str(path), "workload": workload.describe(),
                     "baseline": self.tuner.baseline, "baseline_tuning_file": used.get(pipeline),
                     "kernels": kernel_hash(pipeline)}

    def describe(self) -> dict:
        return self.info

    def evaluate(self, params: dict) -> dict:
        out = self.tuner.evaluate(params)
        out["fingerprint_id"] = self.info["fingerprint_id"]
        now = kernel_hash(self.info["pipeline"])
        if now != self.info["kernels"] and out.get("status") == "ok":
            # the point may have been built from other sources than the anchor: not comparable
            out.update(status="error", error=f"the kernel sources changed during the sweep "
                       f"({self.info['kernels']} -> {now})")
        out["kernels"] = now
        return out


# ------------------------------------------------------------------------------ the sweep ----
def make_sampler(strategy: str, seed: int):
    import optuna

    if strategy == "brute":
        import warnings

        class Brute(optuna.samplers.BruteForceSampler):
            def after_trial(self, study, trial, state, values):
                # the exhausted space calls study.stop(), which only works inside optimize();
                # driven by ask-and-tell, the sweep stops by itself when every point is done
                try:
                    super().after_trial(study, trial, state, values)
                except RuntimeError:
                    pass

        with warnings.catch_warnings():  # "experimental" since Optuna 3.1, stable in use
            warnings.simplefilter("ignore")
            return Brute(seed=seed)
    if strategy == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if strategy == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=4)
    if strategy == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=6)
    raise ParamError(f"--strategy must be one of {', '.join(STRATEGIES)}, not {strategy!r}")


def _import_optuna():
    try:
        import optuna
    except ImportError:
        raise InputError("lsdflow tune needs Optuna: pip install 'lsdflow[tune]' (or optuna)") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


@dataclass
class SweepPaths:
    json: Path
    csv: Path
    png: Path
    cache: Path

    @classmethod
    def of(cls, out: Path) -> "SweepPaths":
        out = Path(out)
        stem = out.with_suffix("") if out.suffix == ".json" else out
        return cls(stem.with_suffix(".json"), stem.with_suffix(".csv"), stem.with_suffix(".png"),
                   stem.with_suffix(".cache.jsonl"))


def _context_key(info: dict, config: dict) -> str:
    ctx = {k: info[k] for k in ("pipeline", "fingerprint_id", "width", "height", "sequence",
                                "workload", "baseline", "kernels")}
    ctx["repeats"] = config.get("repeats")
    ctx["accuracy"] = config.get("precision") == "sweep"
    return hashlib.sha256(json.dumps(ctx, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_cache(path: Path, context: str) -> tuple[dict[str, dict], int]:
    """({point key: result} of this context, lines of other contexts ignored)."""
    done, other = {}, 0
    if not path.is_file():
        return done, other
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by an interrupted write
        if entry.get("context") != context:
            other += 1
            continue
        done[entry["key"]] = entry["result"]
    return done, other


def _short(values: Mapping[str, Any], swept) -> str:
    return " ".join(f"{k.split('_', 1)[1]}={values[k]}" for k in swept)


def run_sweep(config: dict, workers: list, budget: int, strategy: str = "tpe",
              time_limit: float | None = None, paths: SweepPaths | None = None,
              resume: bool = False, precision: str = "keep", restrict=None, seed: int = 0,
              quiet: bool = False, get=None) -> dict:
    """The sweep (module docstring) with ``workers``: objects with ``describe()`` and
    ``evaluate(params)`` (SweepWorker, or Ray actor handles with ``get=ray.get``). Returns the
    results object (also written to ``paths``)."""
    from .progress import Progress

    optuna = _import_optuna()
    call = get or (lambda x: x)
    infos = [call(w.describe()) for w in workers]
    info = infos[0]
    ids = {i["fingerprint_id"] for i in infos}
    if len(ids) > 1:
        raise InputError("the sweep's workers are on different kinds of device (fingerprints "
                         f"{', '.join(sorted(ids))}): one timing table holds one kind only")
    pipeline = info["pipeline"]
    table = table_of(pipeline)
    w, h = info["width"], info["height"]
    swept, fixed = search_space(pipeline, w, h, info["baseline"], precision, restrict)
    feasible = enumerate_space(pipeline, swept, fixed, w, h)
    if not feasible:
        raise ParamError("the search space has no feasible point")
    context = _context_key(info, config)
    done: dict[str, dict] = {}
    if paths is not None:
        paths.json.parent.mkdir(parents=True, exist_ok=True)
        if resume:
            done, _ = read_cache(paths.cache, context)
        elif paths.cache.exists():
            paths.cache.unlink()
    distributions = {n: optuna.distributions.CategoricalDistribution(list(c))
                     for n, c in swept.items()}
    study = optuna.create_study(direction="minimize", sampler=make_sampler(strategy, seed))
    results: list[dict] = []
    feasible_keys = {point_key(p) for p in feasible}
    for key, res in done.items():
        if key not in feasible_keys:
            continue
        res = dict(res, cached=True)
        results.append(res)
        params = {n: res["params"][n] for n in swept}
        if res.get("status") == "ok":
            study.add_trial(optuna.trial.create_trial(params=params, distributions=distributions,
                                                      value=res["ratio"]))
        else:
            study.add_trial(optuna.trial.create_trial(params=params, distributions=distributions,
                                                      state=optuna.trial.TrialState.FAIL))
    base_key = point_key(table.resolve(info["baseline"]))
    if base_key in feasible_keys and base_key not in done:
        study.enqueue_trial({n: info["baseline"][n] for n in swept})
    budget = max(1, min(int(budget), len(feasible)))
    bar = Progress(budget, f"tune {pipeline}", enabled=not quiet)
    seen = {point_key(r["params"]) for r in results}
    t0 = time.perf_counter()
    attempts, limit = 0, 200 * budget + 1000
    bar.update(len(results), _best_note(results, swept))

    def evaluated() -> int:
        return len(results)

    while evaluated() < budget and attempts < limit and len(seen) < len(feasible):
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            break
        batch = []
        while len(batch) < len(workers) and evaluated() + len(batch) < budget and attempts < limit:
            attempts += 1
            trial = study.ask(distributions)
            values = dict(fixed)
            values.update(trial.params)
            why = check_point(pipeline, values, w, h)
            if why is not None:
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                continue
            key = point_key(table.resolve(values))
            if key in seen:
                prev = next((r for r in results if point_key(r["params"]) == key), None)
                if prev is not None and prev.get("status") == "ok":
                    study.tell(trial, prev["ratio"])
                else:
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
                continue
            seen.add(key)
            batch.append((trial, table.resolve(values), key))
        if not batch:
            break
        futures = [workers[i % len(workers)].evaluate(v) for i, (_, v, _) in enumerate(batch)]
        for (trial, values, key), fut in zip(batch, futures):
            try:
                res = call(fut)
            except Exception as exc:  # noqa: BLE001 (a failed task is reported, not lost)
                res = {"params": values, "status": "error", "check": None,
                       "error": f"task failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"}
            if res.get("fingerprint_id", info["fingerprint_id"]) != info["fingerprint_id"]:
                res = dict(res, status="error", error="timed on another kind of device "
                           f"({res.get('fingerprint_id')}); refused")
            res["trial"] = len(results)
            res["cached"] = False
            results.append(res)
            if res.get("status") == "ok":
                study.tell(trial, res["ratio"])
            else:
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
            if paths is not None:
                with open(paths.cache, "a") as fh:
                    fh.write(json.dumps({"context": context, "key": key, "result": res},
                                        default=_json_default) + "\n")
            bar.update(len(results), _best_note(results, swept))
    bar.close()
    out = {
        "format": RESULTS_FORMAT, "version": 1, "pipeline": pipeline,
        "device": info["device"], "fingerprint": info["fingerprint"],
        "fingerprint_id": info["fingerprint_id"], "image_size": f"{w}x{h}",
        "sequence": info["sequence"], "workload": info["workload"],
        "baseline": info["baseline"], "baseline_tuning_file": info["baseline_tuning_file"],
        "strategy": strategy, "budget": budget, "precision": precision,
        "space": {n: list(c) for n, c in swept.items()}, "fixed": fixed,
        "feasible_points": len(feasible), "repeats": config.get("repeats"),
        "elapsed_s": time.perf_counter() - t0,
        "points": results, "best": select_best(results),
    }
    if paths is not None:
        write_results(paths, out)
    return out


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def select_best(points: list[dict]) -> dict | None:
    """The passing point of smallest ratio; a point whose answer check failed is never chosen."""
    ok = [p for p in points if p.get("status") == "ok" and p.get("check") == "passed"
          and p.get("ratio") is not None and np.isfinite(p["ratio"])]
    return min(ok, key=lambda p: p["ratio"]) if ok else None


def _best_note(results: list[dict], swept) -> str:
    b = select_best(results)
    return "" if b is None else f"best {b['ratio']:.3f}x {_short(b['params'], swept)}"


# ----------------------------------------------------------------------------- outputs ----
CSV_FIELDS = ["trial", "status", "check", "ratio", "median_ms", "p95_ms", "p99_ms",
              "baseline_median_ms", "build_s", "cached", "error"]


def _rows(out: dict) -> tuple[list[str], list[list]]:
    names = list(table_of(out["pipeline"]).params)
    acc_names = sorted({k for p in out["points"] for k in (p.get("accuracy") or {})})
    header = CSV_FIELDS[:1] + names + CSV_FIELDS[1:] + acc_names
    rows = []
    for p in out["points"]:
        acc = p.get("accuracy") or {}
        rows.append([p.get("trial")] + [p["params"].get(n) for n in names] +
                    [p.get(f) for f in CSV_FIELDS[1:]] + [acc.get(a) for a in acc_names])
    return header, rows


def write_results(paths: SweepPaths, out: dict) -> None:
    from .io import write_json, write_text

    write_json(paths.json, json.loads(json.dumps(out, default=_json_default)))
    header, rows = _rows(out)
    buf = _io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(header)
    wr.writerows(rows)
    write_text(paths.csv, buf.getvalue())
    try:
        plot_sweep(paths.png, out)
    except ImportError:
        pass


def plot_sweep(path: Path, out: dict) -> None:
    """Time per point against each swept parameter (best marked, failed points as crosses), and
    the Pareto front of time against accuracy where the precision varies."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [p for p in out["points"] if p.get("ratio") is not None]
    names = list(out["space"]) or list(out["fixed"])[:1]
    fpn = FIXED_POINT[out["pipeline"]]
    err_key = "sum_rel_err" if out["pipeline"] == "tracking" else "idepth_rel_err_median"
    pareto = [p for p in pts if (p.get("accuracy") or {}).get(err_key) is not None
              and p.get("status") == "ok"]
    varies = len({p["params"].get(fpn) for p in pts}) > 1
    n = len(names) + (1 if varies and pareto else 0)
    cols = min(3, max(n, 1))
    rows = -(-max(n, 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    best = out.get("best")
    for ax, name in zip(axes.flat, names):
        choices = out["space"].get(name, [out["fixed"].get(name)])
        pos = {str(c): i for i, c in enumerate(choices)}
        for p in pts:
            x = pos.get(str(p["params"].get(name)), 0)
            ok = p.get("status") == "ok"
            ax.scatter([x], [p["ratio"]], marker="o" if ok else "x",
                       color="tab:blue" if ok else "tab:red", s=18)
        if best is not None:
            ax.scatter([pos.get(str(best["params"].get(name)), 0)], [best["ratio"]],
                       marker="*", s=160, color="gold", edgecolor="k", zorder=5, label="best")
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_xticks(range(len(choices)), [str(c) for c in choices])
        ax.set_xlabel(name)
        ax.set_ylabel("time / baseline (same passes)")
    if varies and pareto:
        ax = axes.flat[len(names)]
        xs = [max(p["accuracy"][err_key], 1e-12) for p in pareto]
        ys = [p["ratio"] for p in pareto]
        colors = ["tab:orange" if p["params"].get(fpn) else "tab:blue" for p in pareto]
        ax.scatter(xs, ys, c=colors, s=18)
        front, best_y = [], float("inf")
        for x, y in sorted(zip(xs, ys)):
            if y < best_y:
                front.append((x, y))
                best_y = y
        ax.plot(*zip(*front), "k--", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_xlabel(f"{err_key} vs float ref. (orange: Q8.8)", fontsize=8)
        ax.set_ylabel("time / baseline")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"lsdflow tune {out['pipeline']}: {len(out['points'])} points on "
                 f"{out['device']} ({out['image_size']})\nx: failed answer check, star: best; "
                 "Pareto plot: bit-exact float points at 1e-12", fontsize=8)
    fig.tight_layout()
    from .io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def show(path: str | Path) -> str:
    """The table of a results file (``lsdflow tune --show FILE``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"--show: {path} does not exist")
    try:
        out = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"--show: {path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(out, dict) or out.get("format") != RESULTS_FORMAT:
        raise InputError(f"--show: {path} is not an lsdflow tune results file (field 'format')")
    swept = list(out.get("space") or {})
    lines = [f"{out['pipeline']} on {out['device']} [{out['fingerprint_id']}] "
             f"{out['image_size']}, {out['strategy']}, {len(out['points'])} points; ratio = time "
             "/ baseline's in the same interleaved passes"]
    head = f"{'#':>3} {'status':7} {'ratio':>6} {'median':>7} {'p95':>7} {'p99':>7} {'build':>6}  point"
    lines.append(head)
    best = out.get("best")
    bkey = point_key(best["params"]) if best else None
    order = sorted(out["points"], key=lambda p: (p.get("status") != "ok", p.get("ratio") or 9e9))
    for p in order:
        def f(v, fmt="7.2f"):
            return format(v, fmt) if isinstance(v, (int, float)) else " " * int(fmt.split(".")[0])
        mark = " *" if bkey and point_key(p["params"]) == bkey else ""
        note = "" if p.get("status") == "ok" else f"  [{p.get('check') or p.get('error')}]"
        lines.append(f"{p.get('trial', ''):>3} {p.get('status', ''):7} {f(p.get('ratio'), '6.3f')} "
                     f"{f(p.get('median_ms'))} {f(p.get('p95_ms'))} {f(p.get('p99_ms'))} "
                     f"{f(p.get('build_s'), '6.1f')}  {_short(p['params'], swept)}{mark}{note}")
    if best:
        lines.append(f"best: {_short(best['params'], swept)} ratio {best['ratio']:.3f}")
    if out.get("tuning_file"):
        lines.append(f"tuning file: {out['tuning_file']}")
    return "\n".join(lines)


def write_tuning_file(out: dict, folder: Path | None = None, path: Path | None = None) -> Path | None:
    """The best point as a tuning file keyed by fingerprint and image size (None: no best)."""
    from .params import save_tuning
    from .resources import tuning_dir

    best = out.get("best")
    if best is None:
        return None
    if path is None:
        dev = out["device"].lower()
        slug = "pocl-" + dev.rsplit("/", 1)[-1].strip().split("-")[0] if "portable" in dev else \
            "".join(c if c.isalnum() else "-" for c in dev.rsplit("/", 1)[-1].strip())[:24]
        folder = Path(folder) if folder is not None else tuning_dir()
        path = folder / f"{out['pipeline']}-{slug}-{out['fingerprint_id']}-{out['image_size']}.json"
    base = next((p for p in out["points"] if point_key(p["params"]) == point_key(out["baseline"])
                 and p.get("status") == "ok"), None)
    measured = {
        "swept": f"lsdflow tune {out['pipeline']} ({out['strategy']}, {len(out['points'])} points, "
                 f"{out['repeats']} interleaved repeats)",
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "ratio_vs_baseline": best["ratio"],
        "median_ms": best["median_ms"], "p95_ms": best["p95_ms"], "p99_ms": best["p99_ms"],
        "baseline_median_ms": best["baseline_median_ms"],
        "baseline_tuning_file": out.get("baseline_tuning_file"),
        "baseline_vs_itself": base["ratio"] if base else None,
        "sequence": out["sequence"], "workload": out["workload"],
        "cpu": out["fingerprint"].get("cpu_model_name"),
    }
    table = table_of(out["pipeline"])
    save_tuning(path, table, best["params"], out["device"], measured,
                fingerprint=out["fingerprint"], size=out["image_size"])
    return path


# --------------------------------------------------------------------------- command line ----
def add_parser(sub) -> None:
    from pathlib import Path as _P

    p = sub.add_parser("tune", help="sweep a pipeline's design points on recorded work; write the "
                                    "results and the best point as a tuning file")
    p.add_argument("pipeline", nargs="?", choices=PIPELINES + ("all",),
                   help="which pipeline's table to sweep (all: each in turn); sim3: keyframe "
                        "pairs aligned from the sequence's depth images")
    p.add_argument("sequence", type=_P, nargs="?",
                   help="sequence with depth and ground truth (default: the bench's rendered "
                        "640x480 one)")
    p.add_argument("--budget", type=int, default=12, metavar="N",
                   help="points to build, check and time (default 12; finished points of a "
                        "resumed sweep count)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="start no new point after S seconds")
    p.add_argument("--strategy", choices=STRATEGIES, default="tpe",
                   help="Optuna sampler: brute (every point in turn), random, tpe (default), nsga2")
    p.add_argument("--out", type=_P, metavar="FILE",
                   help="results JSON (CSV, PNG and the .cache.jsonl beside it; default: "
                        "tuning/results/<pipeline>-<fingerprint>-<WxH>.json)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the cache beside --out: finished points are not run again")
    p.add_argument("--frames", type=int, default=20, help="frames of the recorded run (default 20)")
    p.add_argument("--repeats", type=int, default=3,
                   help="interleaved timed passes per point (default 3)")
    p.add_argument("--check-items", type=int, metavar="K",
                   help="frames (updates) held to the NumPy reference (default 3 tracking, 2 "
                        "mapping)")
    p.add_argument("--precision", choices=("keep", "sweep"), default="keep",
                   help="keep: hold the fixed-point switch at the baseline's (default); sweep: "
                        "sweep it too (the answer changes: docs/precision.md)")
    p.add_argument("--space", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="narrow a parameter's values (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the strategy")
    p.add_argument("--tuning-out", type=_P, metavar="FILE",
                   help="where to write the best point's tuning file (default: tuning/, named by "
                        "pipeline, device, fingerprint and size)")
    p.add_argument("--no-tuning-file", action="store_true", help="write no tuning file")
    p.add_argument("--show", type=_P, metavar="FILE", help="print the table of a results file")
    p.add_argument("--fingerprint", action="store_true",
                   help="print the device's fingerprint and the Ray resource a node of this kind "
                        "offers (docs/tuning.md), then exit")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="evaluate points in Ray actors: a cluster address, auto, or local (start "
                        "one here); see docs/tuning.md for mixed clusters")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--calib", metavar="FILE", help="camera calibration file")
    p.add_argument("--camera", choices=("tum1", "tum2", "tum3"), help="TUM Freiburg camera preset")
    p.add_argument("--max-frames", type=int, metavar="N", help="read at most N frames")
    p.add_argument("--device", metavar="SPEC", help="OpenCL device (see lsdflow devices)")
    p.add_argument("--tuning", metavar="FILE", help="baseline tracking tuning file")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="baseline tracking parameter override")
    p.add_argument("--map-tuning", metavar="FILE", help="baseline mapping tuning file")
    p.add_argument("--map-param", action="append", default=[], metavar="NAME=VALUE",
                   help="baseline mapping parameter override")
    p.add_argument("--sim3-param", action="append", default=[], metavar="NAME=VALUE",
                   help="baseline Sim(3) parameter override")


def _config(args, pipeline: str) -> dict:
    return {"pipeline": pipeline, "sequence": str(args.sequence) if args.sequence else None,
            "frames": args.frames, "calib": args.calib, "camera": args.camera,
            "max_frames": args.max_frames, "device": args.device, "repeats": args.repeats,
            "tuning": args.tuning, "param": args.param, "map_tuning": args.map_tuning,
            "map_param": args.map_param, "sim3_param": args.sim3_param,
            "precision": args.precision,
            **({"check_items": args.check_items} if args.check_items else {})}


def ray_workers(address: str, config: dict, n: int = 1):
    """Ray actors for a sweep (docs/tuning.md): pinned to nodes that offer the custom resource
    of this machine's device fingerprint when the cluster names such resources."""
    from .raytools import ray_init

    ray = ray_init(address)
    from .fingerprint import device_fingerprint, ray_resource
    from .opencl import default_runtime

    want = config.get("fingerprint_resource")
    if want is None:  # the device the sweep is for: as the worker will choose it
        rt = default_runtime(config.get("device"),
                             "mapping" if config["pipeline"] == "mapping" else "tracking")
        want = ray_resource(device_fingerprint(rt.device))
    resources = ray.cluster_resources()
    named = [k for k in resources if k.startswith("lsdflow-device-")]
    opts: dict = {"num_cpus": 1}
    if named:
        if want not in resources:
            raise InputError(f"--ray: no node of the cluster offers {want} (it offers "
                             f"{', '.join(sorted(named))}); points are timed on the kind of "
                             "device they are for")
        opts["resources"] = {want: 1}
    Actor = ray.remote(SweepWorker)
    return [Actor.options(**opts).remote(config) for _ in range(n)], ray


class _RemoteWorker:
    """A Ray actor handle seen like a SweepWorker (methods return object refs)."""

    def __init__(self, actor):
        self.actor = actor

    def describe(self):
        return self.actor.describe.remote()

    def evaluate(self, params):
        return self.actor.evaluate.remote(params)


def cmd_tune(args) -> int:
    import sys

    if args.show is not None:
        print(show(args.show))
        return 0
    if args.fingerprint:
        from .fingerprint import device_fingerprint, fingerprint_id, ray_resource
        from .opencl import default_runtime

        rt = default_runtime(args.device, "mapping" if args.pipeline == "mapping" else "tracking")
        fp = device_fingerprint(rt.device)
        print(json.dumps({"device": rt.name, "fingerprint": fp, "id": fingerprint_id(fp),
                          "ray_resource": ray_resource(fp)}, indent=2))
        return 0
    if args.pipeline is None:
        raise InputError("lsdflow tune: name a pipeline (tracking, mapping, all) or --show FILE")
    if args.budget < 1:
        raise ParamError(f"--budget must be at least 1, got {args.budget}")
    for flag, value, low in (("--frames", args.frames, 1), ("--repeats", args.repeats, 1),
                             ("--check-items", args.check_items, 1), ("--seed", args.seed, 0),
                             ("--max-frames", args.max_frames, 1)):
        if value is not None and value < low:
            raise ParamError(f"{flag} must be at least {low}, got {value}")
    if args.time_limit is not None and not (args.time_limit > 0 and math.isfinite(args.time_limit)):
        raise ParamError(f"--time-limit must be a number of seconds > 0, got {args.time_limit}")
    restrict = parse_space(args.space)
    pipelines = PIPELINES if args.pipeline == "all" else (args.pipeline,)
    known = {n for p in pipelines for n in table_of(p).params}
    for name in restrict:
        if name not in known:
            raise ParamError(f"--space: unknown parameter {name!r} for {args.pipeline}")
    per_pipeline = {}
    for pipeline in pipelines:  # checked before anything is recorded or built
        table = table_of(pipeline)
        mine = {n: v for n, v in restrict.items() if n in table.params}
        per_pipeline[pipeline] = {n: tuple(table.params[n].check(x, f"--space {n}") for x in v)
                                  for n, v in mine.items()}
    _import_optuna()
    for pipeline in pipelines:
        config = _config(args, pipeline)
        restrict = per_pipeline[pipeline]
        get = None
        if args.ray:
            actors, ray = ray_workers(args.ray, config)
            workers = [_RemoteWorker(a) for a in actors]
            get = ray.get
        else:
            workers = [SweepWorker(config)]
        info = (get or (lambda x: x))(workers[0].describe())
        if args.out is not None:
            out_path = args.out if len(pipelines) == 1 else \
                args.out.with_name(f"{args.out.with_suffix('').name}-{pipeline}.json")
        else:
            from .resources import tuning_dir

            out_path = tuning_dir() / "results" / (
                f"{pipeline}-{info['fingerprint_id']}-{info['width']}x{info['height']}.json")
        paths = SweepPaths.of(out_path)
        res = run_sweep(config, workers, args.budget, args.strategy, args.time_limit, paths,
                        args.resume, args.precision, restrict, args.seed, args.quiet, get)
        tf = None
        if not args.no_tuning_file:
            tf = write_tuning_file(res, path=args.tuning_out if len(pipelines) == 1 else None)
            if tf is not None:
                res["tuning_file"] = str(tf)
                write_results(paths, res)
        print(show(paths.json))
        print(f"results: {paths.json} (+ .csv, .png; cache {paths.cache.name})")
        if tf is None and not args.no_tuning_file:
            print("no point passed its answer check: no tuning file written", file=sys.stderr)
    return 0
