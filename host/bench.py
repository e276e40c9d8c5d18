"""Benchmarks: numbers printed by ``lsdflow bench``, never asserted in tests.

``bench_tracking``: the depth-source tracking loop over a sequence (by default a rendered
640x480 synthetic one, cached under the system temp folder), after one untimed warm-up pass so
PoCL's lazy per-size compilation is not counted. ``track_ms`` is all LM iterations of one frame,
levels 4 -> 1 (the time of ``SE3Tracker.track``); the same (keyframe, frame, initial pose)
triples are then tracked with the NumPy reference evaluator for ``reference_ms``.

``bench_mapping``: keyframe updates of a ground-truth-pose mapping run, captured and replayed
(:mod:`lsdflow.replay`), optionally on several ``--compare`` variants.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from . import constants as C
from .stats import percentiles


def _nan_percentiles(values) -> dict:
    return percentiles(values, empty=float("nan"))


def default_bench_sequence(frames: int) -> Path:
    from .synth import render_sequence

    path = Path(tempfile.gettempdir()) / f"lsdflow-bench-xyz-{frames}f-640x480"
    if not (path / "rgb.txt").is_file():
        render_sequence(path, frames=frames, motion="xyz", seed=0, overwrite=True)
    return path


def bench_tracking(args, rt, params: dict) -> dict:
    from .datasets import open_sequence, reader_options
    from .system import build_system
    from .tracker import ReferenceEvaluator, SE3Tracker

    n = args.frames + 1
    path = args.sequence if args.sequence is not None else default_bench_sequence(n)
    seq = open_sequence(path, max_frames=args.max_frames or n, **reader_options(args))
    frames = [seq[i] for i in range(min(n, len(seq)))]

    warm = build_system(rt, seq.camera, depth_source="dataset", tracking_params=params)
    for f in frames:
        warm.process(f)
    warm.close()  # joins its back-end thread (one left running aborts the process at exit)

    system = build_system(rt, seq.camera, depth_source="dataset", tracking_params=params)
    pairs = []
    for f in frames:
        kf = system.keyframe
        init = system.motion_prior if kf is not None else None
        rec = system.process(f)
        if rec.evaluations:
            pairs.append((kf, f, init, rec))
    system.close()
    tracked = [p[3] for p in pairs]
    if not tracked:
        from .errors import InputError

        raise InputError(f"{path}: {len(frames)} frame(s) gave no tracked frame to time; "
                         "bench --what tracking needs at least 2 frames")
    track = _nan_percentiles([r.track_ms for r in tracked])
    pyr = _nan_percentiles([r.pyramid_ms for r in system.records])

    tracker = SE3Tracker()
    ref_ms = []
    from .pyramid import FramePyramid

    for kf, f, init, _ in pairs[:max(0, args.reference_frames)]:
        pyramid = FramePyramid(rt, f.camera, fixed_point=system.tracking.fixed_point).load(f.image)
        ev = ReferenceEvaluator.from_device(kf.reference, pyramid, system.tracking.fixed_point)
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
        "keyframes": len(system.store),
        "lost_frames": sum(r.lost for r in tracked),
        "params": params,
        "levels": f"{C.SE3_TRACKING_MAX_LEVEL - 1}..{C.SE3_TRACKING_MIN_LEVEL}",
    }
    return result


def bench_mapping(args, rt, tracking_params: dict, mapping_params: dict) -> dict:
    """Time keyframe updates of the mapping core on a sequence mapped with ground-truth poses.

    One untimed warm-up pass over the frames, then a timed pass whose every update counts
    (``map_ms``: one whole update, observe + fill + regularise + setDepth, kernels and the
    statistics read-back). With ``repeats`` > 1 each update of the timed pass is then run that many
    more times on its very inputs and ``map_ms_*`` are percentiles over the updates of each
    update's median (``map_ms_single_pass_*``: the timed pass alone). The first
    ``reference_frames`` updates are repeated with the NumPy reference on the very same inputs.
    With ``--compare`` the captured updates are also run on each variant
    (:func:`lsdflow.replay.compare_mapping`).
    """
    from .datasets import open_sequence, reader_options
    from .datasets.groundtruth import groundtruth_matrices
    from .mapping import codes
    from .reference.mapping import update as reference_update
    from .replay import UpdateCapture, compare_mapping, parse_compare, replay_updates
    from .system import build_system

    from .mapping.params import fit_to_camera

    n = args.frames + 1
    path = args.sequence if args.sequence is not None else default_bench_sequence(n)
    seq = open_sequence(path, max_frames=args.max_frames or n, **reader_options(args))
    mapping_params = fit_to_camera(mapping_params, seq.camera.width, getattr(args, "map_param", []))
    variants = parse_compare(list(getattr(args, "compare", None) or []), mapping_params)
    gt = groundtruth_matrices(seq, seq.groundtruth_source or str(path))
    frames = [seq[i] for i in range(min(n, len(seq)))]

    def mapping_run(observer=None):
        return build_system(rt, seq.camera, "groundtruth", tracking_params=tracking_params,
                            mapping_params=mapping_params, groundtruth=gt, map_observer=observer)

    warm = mapping_run()
    for f in frames:
        warm.process(f)
    capture = UpdateCapture()
    system = mapping_run(capture)
    for f in frames:
        system.process(f)
    updates = [m for m in system.map_records if m.kind == "update"]
    if not updates:
        from .errors import InputError

        raise InputError(f"{path}: {len(frames)} frame(s) gave no keyframe update to time; "
                         "bench --what mapping needs at least 2 frames")
    single = _nan_percentiles([m.ms for m in updates])
    repeats = int(getattr(args, "repeats", 1))
    per_update = replay_updates(rt, system.depth.pipe, capture.updates, repeats) \
        if repeats > 1 else [m.ms for m in updates]
    ms = _nan_percentiles(per_update)
    hist = np.sum([m.stats["scan_steps_histogram"] for m in updates], axis=0)
    steps = np.repeat(np.arange(len(hist)), hist)[hist[0]:] if hist.sum() > hist[0] else np.zeros(1)
    ref_ms = []
    for rec, kfi, kfc, refc, flags, u in capture.updates[:max(0, args.reference_frames)]:
        t0 = time.perf_counter()
        reference_update(rec, kfi, kfc, refc, flags, u, system.depth.pipe.band)
        ref_ms.append((time.perf_counter() - t0) * 1e3)
    cam = seq.camera
    compared = compare_mapping(rt, cam, capture.updates, variants, repeats) if variants else None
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
        "keyframe_change_ms_median": _nan_percentiles([m.ms for m in system.map_records if m.kind == "keyframe"]).get("median"),
        "params": mapping_params,
        "max_steps": codes.MAX_STEPS,
        **({"compare": compared} if compared is not None else {}),
    }
