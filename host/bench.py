"""Benchmarks: numbers printed by ``lsdflow bench``, never asserted in tests.

``bench_tracking``: the depth-source tracking loop over a sequence (by default a rendered
640x480 synthetic one, cached under the system temp folder), after one untimed warm-up pass so
PoCL's lazy per-size compilation is not counted. ``track_ms`` is all LM iterations of one frame,
levels 4 -> 1 (the time of ``SE3Tracker.track``); the same (keyframe, frame, initial pose)
triples are then tracked with the NumPy reference evaluator for ``reference_ms``.
"""
from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import constants as C


def default_bench_sequence(frames: int) -> Path:
    from .synth import render_sequence

    path = Path(tempfile.gettempdir()) / f"lsdflow-bench-xyz-{frames}f-640x480"
    if not (path / "rgb.txt").is_file():
        render_sequence(path, frames=frames, motion="xyz", seed=0, overwrite=True)
    return path


def _percentiles(ms: list[float]) -> dict:
    a = np.asarray(ms, np.float64)
    if a.size == 0:
        return {"median": float("nan"), "p95": float("nan"), "p99": float("nan"),
                "mean": float("nan"), "max": float("nan")}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "p99": float(np.percentile(a, 99)), "mean": float(a.mean()), "max": float(a.max())}


def bench_tracking(args, rt, params: dict) -> dict:
    from .datasets import open_sequence
    from .system import DepthSourceSystem
    from .tracker import ReferenceEvaluator, SE3Tracker

    n = args.frames + 1
    path = args.sequence if args.sequence is not None else default_bench_sequence(n)
    seq = open_sequence(path, calib=args.calib, camera=args.camera, max_frames=args.max_frames or n)
    frames = [seq[i] for i in range(min(n, len(seq)))]

    warm = DepthSourceSystem(rt, seq.camera, params)
    for f in frames:
        warm.process(f)

    system = DepthSourceSystem(rt, seq.camera, params)
    pairs = []
    for f in frames:
        kf = system.keyframe
        init = system._last_frame_to_kf.inverse() if kf is not None else None
        rec = system.process(f)
        if rec.evaluations:
            pairs.append((kf, f, init, rec))
    tracked = [p[3] for p in pairs]
    track = _percentiles([r.track_ms for r in tracked])
    pyr = _percentiles([r.pyramid_ms for r in system.records])

    tracker = SE3Tracker()
    ref_ms = []
    from .pyramid import FramePyramid

    for kf, f, init, _ in pairs[:max(0, args.reference_frames)]:
        pyramid = FramePyramid(rt, f.camera, fixed_point=system.pipeline.fixed_point).load(f.image)
        ev = ReferenceEvaluator.from_device(kf.reference, pyramid, system.pipeline.fixed_point)
        t0 = time.perf_counter()
        tracker.track(ev, init)
        ref_ms.append((time.perf_counter() - t0) * 1e3)

    cam = seq.camera
    result = {
        "what": "tracking",
        "device": rt.name,
        "sequence": str(path),
        "input_size": f"{cam.width}x{cam.height}",
        "frames": len(tracked),
        "track_ms_median": track["median"],
        "track_ms_p95": track["p95"],
        "track_ms_p99": track["p99"],
        "track_ms_mean": track["mean"],
        "reference_ms_median": float(np.median(ref_ms)) if ref_ms else None,
        "reference_frames": len(ref_ms),
        "speedup_vs_reference": (float(np.median(ref_ms)) / track["median"]) if ref_ms else None,
        "keypoints_median": float(np.median([r.keypoints for r in tracked])),
        "evaluations_median": float(np.median([sum(r.evaluations.values()) for r in tracked])),
        "pyramid_ms_median": pyr["median"],
        "keyframes": len(system.keyframes),
        "lost_frames": sum(r.lost for r in tracked),
        "params": params,
        "levels": f"{C.SE3_TRACKING_MAX_LEVEL - 1}..{C.SE3_TRACKING_MIN_LEVEL}",
    }
    return result


class _CapturedInputs:
    """Device buffers for the inputs of captured updates (``DepthMap.capture``), reused from one
    update to the next: ``args(captured)`` uploads one update's inputs and returns the arguments
    of ``MappingPipeline.update``."""

    def __init__(self, rt) -> None:
        self.rt = rt
        self.bufs: dict = {}

    def _upload(self, name: str, a: np.ndarray):
        import pyopencl as cl

        a = np.ascontiguousarray(a)
        if name not in self.bufs or self.bufs[name].size != a.nbytes:
            self.bufs[name] = cl.Buffer(self.rt.context, cl.mem_flags.READ_WRITE, a.nbytes)
        cl.enqueue_copy(self.rt.queue, self.bufs[name], a)
        return self.bufs[name]

    def args(self, captured: tuple) -> tuple:
        rec, kfi, kfc, refc, flags, u = captured
        return (self._upload("records", rec), self._upload("records_out", rec),
                self._upload("kf_image", kfi), self._upload("kf_cache", kfc),
                self._upload("ref_cache", refc),
                None if flags is None else self._upload("flags", np.ascontiguousarray(flags, np.uint8)),
                u)


def _replay_updates(rt, pipe, capture: list, repeats: int) -> list[float]:
    """Each captured update run ``repeats`` more times on its very inputs: the median time of each.

    The work of an update depends only on its inputs, so the spread of one update's repeats is the
    machine's own noise (this VM's speed drifts by tens of percent within seconds); the median
    keeps the update-to-update variation that the percentiles are meant to show. The repeats are
    whole passes over the captured updates, so one update's runs lie seconds apart, not in the
    same slow (or fast) moment of the machine.
    """
    import pyopencl as cl

    q = rt.queue
    inputs = _CapturedInputs(rt)
    heat = np.empty((pipe.height, pipe.width), np.int32)
    cl.enqueue_copy(q, heat, pipe.heat, is_blocking=True)  # the run's heat map stays as it was
    times: list[list[float]] = [[] for _ in capture]
    for _ in range(repeats):
        for k, captured in enumerate(capture):
            times[k].append(pipe.update(*inputs.args(captured)).ms)
    cl.enqueue_copy(q, pipe.heat, heat, is_blocking=True)
    return [float(np.median(t)) for t in times]


@dataclass
class Variant:
    """One side of ``lsdflow bench --what mapping --compare``."""

    label: str
    params: dict               #: the bench's mapping parameters with this variant's overrides
    kernel_dir: Path | None    #: another kernel tree (None: this checkout's kernels/)


def parse_compare(items: list[str], base: dict) -> list[Variant]:
    """``LABEL=[NAME=VALUE,...][@KERNEL_DIR]`` strings -> variants; raises ParamError / InputError.

    Every variant starts from ``base`` (the bench's mapping parameters: tuning file and
    ``--map-param``). The captured updates hold the caches in the bench's format, so
    MAP_FIXED_POINT must stay as it is. KERNEL_DIR is a tree laid out like ``kernels/``, e.g. a
    ``git worktree`` of another commit's ``kernels``.
    """
    from .errors import InputError, ParamError
    from .mapping.params import MAPPING_PARAMS
    from .params import parse_overrides

    out: list[Variant] = []
    for item in items:
        label, eq, rest = item.partition("=")
        label = label.strip()
        if not eq or not label:
            raise ParamError(f"--compare expects LABEL=[NAME=VALUE,...][@KERNEL_DIR], got {item!r}")
        if any(v.label == label for v in out):
            raise ParamError(f"--compare: the label {label!r} is used twice")
        overrides, at, kdir = rest.partition("@")
        names = [x for x in (t.strip() for t in overrides.split(",")) if x]
        values = dict(base)
        values.update(parse_overrides(names, MAPPING_PARAMS, f"--compare {label}"))
        values = MAPPING_PARAMS.resolve(values, source=f"--compare {label}")
        if int(values["MAP_FIXED_POINT"]) != int(base["MAP_FIXED_POINT"]):
            raise ParamError(f"--compare {label}: MAP_FIXED_POINT must stay "
                             f"{base['MAP_FIXED_POINT']} (the captured caches are in that format)")
        kernel_dir = None
        if at:
            kernel_dir = Path(kdir.strip()).expanduser()
            need = kernel_dir / ("mapping/fused.cl" if values["MAP_VARIANT"] == "fused"
                                 else "mapping/pipeline.cl")
            if not need.is_file():
                raise InputError(f"--compare {label}: {need} is missing (KERNEL_DIR must be laid out "
                                 "like kernels/)")
        out.append(Variant(label, values, kernel_dir))
    return out


def compare_mapping(rt, camera, capture: list, variants: list[Variant], repeats: int) -> list[dict]:
    """Every captured update run on every variant, interleaved: each update is run by all variants
    in turn (its inputs uploaded afresh for each), the order reversed every other pass, so that
    the machine's drift (tens of percent within seconds here) falls on all variants alike. Per
    variant: the sum over the updates of each update's minimum, the per-update minima and the
    median and maximum of the per-update medians, and whether records, tracking depth and every
    statistic are byte for byte those of the first variant."""
    from .mapping.pipeline import MappingPipeline

    pipes = [MappingPipeline(rt, camera, v.params, v.kernel_dir) for v in variants]
    inputs = _CapturedInputs(rt)
    times = [[[] for _ in capture] for _ in variants]
    differs: list[int | None] = [None for _ in variants]
    first_out: dict[int, tuple] = {}
    for r in range(repeats):
        order = list(range(len(variants)))
        if r % 2:
            order.reverse()
        for k, captured in enumerate(capture):
            for i in order:
                args = inputs.args(captured)  # afresh: records_out must not hold another's output
                res = pipes[i].update(*args)
                times[i][k].append(res.ms)
                if r == 0:
                    d, var = pipes[i].read_depth()
                    got = (pipes[i].read_records(args[1]).tobytes(), d.tobytes(), var.tobytes(),
                           res.stats.tobytes(), res.fstats.tobytes())
                    if i == 0:
                        first_out[k] = got
                    elif got != first_out.get(k, got) and differs[i] is None:
                        differs[i] = k
    out = []
    for i, v in enumerate(variants):
        mins = [min(t) for t in times[i]]
        meds = [float(np.median(t)) for t in times[i]]
        out.append({
            "label": v.label,
            "params": v.params,
            "kernels": str(v.kernel_dir) if v.kernel_dir is not None else None,
            "ms_sum_of_min": float(np.sum(mins)),
            "ms_median_of_medians": float(np.median(meds)) if meds else None,
            "ms_max_of_medians": float(np.max(meds)) if meds else None,
            "ms_per_update_min": [round(m, 3) for m in mins],
            "identical_to_first": differs[i] is None,
            "first_differing_update": differs[i],
        })
    return out


def bench_mapping(args, rt, tracking_params: dict, mapping_params: dict) -> dict:
    """Time keyframe updates of the mapping core on a sequence mapped with ground-truth poses.

    One untimed warm-up pass over the frames, then a timed pass whose every update counts
    (``map_ms``: one whole update, observe + fill + regularise + setDepth, kernels and the
    statistics read-back). With ``repeats`` > 1 each update of the timed pass is then run that many
    more times on its very inputs and ``map_ms_*`` are percentiles over the updates of each
    update's median (``map_ms_single_pass_*``: the timed pass alone). The first
    ``reference_frames`` updates are repeated with the NumPy reference on the very same inputs.
    With ``--compare`` the captured updates are also run on each variant (:func:`compare_mapping`).
    """
    from .cli import _groundtruth_matrices
    from .datasets import open_sequence
    from .mapping import codes
    from .reference.mapping import update as reference_update
    from .slam import MonocularSystem

    variants = parse_compare(list(getattr(args, "compare", None) or []), mapping_params)
    n = args.frames + 1
    path = args.sequence if args.sequence is not None else default_bench_sequence(n)
    seq = open_sequence(path, calib=args.calib, camera=args.camera, max_frames=args.max_frames or n)
    gt = _groundtruth_matrices(seq, str(path))
    frames = [seq[i] for i in range(min(n, len(seq)))]

    warm = MonocularSystem(rt, seq.camera, tracking_params, mapping_params, "groundtruth", gt)
    for f in frames:
        warm.process(f)
    system = MonocularSystem(rt, seq.camera, tracking_params, mapping_params, "groundtruth", gt)
    system.depth.capture = []
    for f in frames:
        system.process(f)
    updates = [m for m in system.map_records if m.kind == "update"]
    single = _percentiles([m.ms for m in updates])
    repeats = int(getattr(args, "repeats", 1))
    per_update = _replay_updates(rt, system.depth.pipe, system.depth.capture, repeats) \
        if repeats > 1 else [m.ms for m in updates]
    ms = _percentiles(per_update)
    hist = np.sum([m.stats["scan_steps_histogram"] for m in updates], axis=0)
    steps = np.repeat(np.arange(len(hist)), hist)[hist[0]:] if hist.sum() > hist[0] else np.zeros(1)
    ref_ms = []
    for rec, kfi, kfc, refc, flags, u in system.depth.capture[:max(0, args.reference_frames)]:
        t0 = time.perf_counter()
        reference_update(rec, kfi, kfc, refc, flags, u, system.depth.pipe.band)
        ref_ms.append((time.perf_counter() - t0) * 1e3)
    cam = seq.camera
    compared = compare_mapping(rt, cam, system.depth.capture, variants, repeats) if variants else None
    return {
        "what": "mapping",
        "device": rt.name,
        "sequence": str(path),
        "input_size": f"{cam.width}x{cam.height}",
        "updates": len(updates),
        "map_ms_median": ms["median"],
        "map_ms_p95": ms["p95"],
        "map_ms_p99": ms["p99"],
        "map_ms_mean": ms["mean"],
        "p99_over_median": ms["p99"] / ms["median"],
        "repeats": repeats,
        "map_ms_per_update": [round(v, 3) for v in per_update],
        "map_ms_single_pass_median": single["median"],
        "map_ms_single_pass_p95": single["p95"],
        "map_ms_single_pass_p99": single["p99"],
        "reference_ms_median": float(np.median(ref_ms)) if ref_ms else None,
        "reference_updates": len(ref_ms),
        "speedup_vs_reference": (float(np.median(ref_ms)) / ms["median"]) if ref_ms else None,
        "scan_steps_median": float(np.median(steps)),
        "scan_steps_mean": float(steps.mean()),
        "scanned_per_update_median": float(np.median([m.stats["scanned"] for m in updates])),
        "scanned_share_median": float(np.median([m.stats["scanned"] for m in updates])) / (cam.width * cam.height),
        "keyframe_change_ms_median": _percentiles([m.ms for m in system.map_records if m.kind == "keyframe"]).get("median"),
        "params": mapping_params,
        "max_steps": codes.MAX_STEPS,
        **({"compare": compared} if compared is not None else {}),
    }
