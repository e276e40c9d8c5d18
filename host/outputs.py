"""The outputs of a run, one writer for every mode (:func:`write_outputs`), and their evaluation.

Every mode writes, all or nothing (staged, then moved into place):

* ``trajectory.txt``: TUM format, camera-to-world, one line per input frame, world = the first
  camera, derived from the keyframe store (with mapping depth in the first keyframe's arbitrary
  units unless the poses are metric);
* ``stats.json``: the run's settings, a summary, one record per frame (and per mapping iteration);
* ``eval.json``: one layout in every mode, ``{"trajectory": T, "depth": D}``. ``T``: the
  trajectory's accuracy against the ground truth (``ate_rmse``, ``ate_mean``, ``ate_median``,
  ``ate_max``, ``rpe_*``, ``n_gt_matched``, ``ate_alignment``, ``align``: ``se3`` with dataset
  depth, metric; ``sim3`` with mapping depth, whose scale is arbitrary, plus ``ate_scale``).
  ``D`` (mapping depth): ``overall`` and per-keyframe ``keyframes`` figures of every finished
  keyframe's inverse depth against its depth image (:func:`evaluate_keyframes`). Either is
  ``{"missing": "<why>"}`` when its metric does not exist for the run (no ground truth, ground-truth
  poses, dataset depth, a static camera that cannot be aligned, ...); a missing number inside
  is ``null``, never NaN;
* ``trajectory.png``, ``tracking_ms.png``;
* with mapping depth also ``keyframes.txt`` and ``keyframes/`` (every finished keyframe's pose,
  inverse depth, variance), ``scan_heatmap.png`` and ``mapping_ms.png``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .keyframes import Keyframe, tum_row
from .stats import percentiles


def summarize(records: list, wall_s: float) -> dict:
    """Frames, keyframes, losses, speed and tracking-time figures of a run's frame records."""
    tracked = [r for r in records if r.evaluations]
    ms = np.array([r.track_ms for r in tracked]) if tracked else np.zeros(0)
    out = {
        "frames": len(records),
        "keyframes": len({r.keyframe_id for r in records}),
        "lost_frames": sum(r.lost for r in records),
        "reinitialisations": sum(r.reinitialised for r in records),
        "wall_s": wall_s,
        "fps": len(records) / wall_s if wall_s > 0 else 0.0,
    }
    if len(ms):
        out.update(track_ms_mean=float(ms.mean()), track_ms_median=float(np.median(ms)),
                   track_ms_p95=float(np.percentile(ms, 95)), track_ms_max=float(ms.max()),
                   evaluations_mean=float(np.mean([sum(r.evaluations.values()) for r in tracked])))
    return out


def evaluate_keyframes(finished: list[Keyframe], metric: bool) -> dict:
    """Depth accuracy of every finished keyframe against its depth image.

    ``metric``: the map is in metres (ground-truth poses); otherwise each keyframe's estimate is
    first scaled by the median of rho_gt / rho (monocular maps have an arbitrary scale).
    """
    from .mapping_io import depth_error_stats

    per_kf, rel_all, cov = [], [], []
    for kf in finished:
        scale = 1.0
        if not metric and kf.depth_gt is not None:
            ok = np.isfinite(kf.idepth) & (kf.depth_gt > 0) & (np.abs(kf.idepth) > 1e-6)
            if np.any(ok):
                scale = float(np.median((1.0 / kf.depth_gt[ok]) / kf.idepth[ok]))
        st = depth_error_stats(kf.idepth, kf.depth_gt, scale)
        st.update(id=kf.id, frame=kf.frame_index, timestamp=kf.timestamp, scale_applied=scale,
                  mapping_updates=kf.updates)
        per_kf.append(st)
        cov.append(st["coverage"])
        if kf.depth_gt is not None:
            est = kf.idepth * scale
            ok = np.isfinite(est) & (kf.depth_gt > 0)
            rho = 1.0 / kf.depth_gt[ok]
            rel_all.append(np.abs(est[ok] - rho) / rho)
    rel = np.concatenate(rel_all) if rel_all else np.zeros(0)
    overall = {"keyframes": len(finished), "coverage_mean": float(np.mean(cov)) if cov else 0.0,
               "evaluated_pixels": int(rel.size), "metric": metric}
    if rel.size:
        overall.update(rel_err_median=float(np.median(rel)), rel_err_p90=float(np.percentile(rel, 90)),
                       share_within_10pct=float(np.mean(rel < 0.1)))
    return {"overall": overall, "keyframes": per_kf}


#: every name a run writes at the top of its output folder (any mode); a reused folder loses
#: those of the previous run before this run's are moved in
OUTPUT_NAMES = ("trajectory.txt", "stats.json", "eval.json", "keyframes.txt", "keyframes",
                "scan_heatmap.png", "mapping_ms.png", "trajectory.png", "tracking_ms.png",
                "depth_error.png", "graph.txt", "map.ply")

#: poses an alignment needs at least, and the plot label of the aligned estimate
_ALIGN = {"se3": (2, "estimate (SE3-aligned)"), "sim3": (3, "estimate (Sim3-aligned)")}


def _evaluate_trajectory(sequence, stamps: np.ndarray, poses: np.ndarray, align: str):
    """(eval dict, named curves for the plot) against the sequence's ground truth; the dict is
    ``{"missing": why}`` when there is no ground truth or the estimate cannot be aligned to it
    (too few matched poses, or a Sim(3) alignment of positions that all coincide: a static
    camera, tracking lost from the first frame). The run's outputs are written all the same."""
    from .errors import InputError
    from .evaluate import evaluate_trajectory, transform_trajectory

    named = {"estimate": poses[:, :3]}
    if not getattr(sequence, "has_groundtruth", False):
        return {"missing": "the sequence has no ground truth"}, named
    gt = sequence.groundtruth_for(stamps)
    ok = np.all(np.isfinite(gt), axis=1)
    need, label = _ALIGN[align]
    if np.count_nonzero(ok) < need:
        return {"missing": f"{np.count_nonzero(ok)} frame(s) have a ground-truth pose within "
                           f"0.02 s; a {align.upper()} alignment needs {need}"}, named
    try:
        ev = evaluate_trajectory(stamps, poses, stamps[ok], gt[ok], align=align)
    except InputError as exc:
        return {"missing": f"the estimate cannot be {align.upper()}-aligned to the ground truth "
                           f"({exc})"}, named
    ev["align"] = align
    A = np.array(ev["ate_alignment"])  # s R | t
    s = float(ev.get("ate_scale", 1.0)) if align == "sim3" else 1.0
    R = A[:3, :3] / s if s > 0 else A[:3, :3]
    aligned = transform_trajectory(poses, R, A[:3, 3], s)
    return ev, {label: aligned[:, :3], "ground truth": gt[ok][:, :3]}


def write_outputs(out_dir: str | Path, system, sequence, run_info: dict, wall_s: float) -> dict:
    """Write the run's outputs (module docstring) for ``system`` (a finished
    :class:`lsdflow.system.SlamSystem`); return ``{"summary": ..., "eval": ...}``.

    All or nothing: everything that reads input (the ground truth) is computed before the first
    file is written; the files are then written into a staging folder inside ``out_dir`` and
    moved into place only when all of them exist. A failure leaves no new file behind, and
    ``out_dir`` itself is removed again if this call created it.
    """
    from . import plots
    from .evaluate import write_tum_trajectory
    from .io import staged_outputs, write_json
    from .mapping_io import write_keyframe, write_keyframe_list

    records = system.records
    maps = system.depth_source.maps
    stamps, poses = system.store.trajectory()
    summary = summarize(records, wall_s)
    stats = {"run": run_info, "summary": summary, "frames": [r.as_json() for r in records]}
    if not maps:
        # tracking on dataset depth: metric poses, the trajectory is the evaluation
        tr, named = _evaluate_trajectory(sequence, stamps, poses, "se3")
        ev = {"trajectory": tr,
              "depth": {"missing": "--depth-source dataset: the depth is the dataset's, not estimated"}}
        result = {"summary": summary, "eval": ev}
        track_title = "tracking time per frame (all LM iterations, levels 4..1)"
    else:
        updates = [m for m in system.map_records if m.kind == "update"]
        summary.update({
            "pose_source": system.pose_source.name,
            "map_updates": len(updates),
            "map_ms": percentiles([m.ms for m in updates]),
            "keyframe_change_ms": percentiles([m.ms for m in system.map_records if m.kind == "keyframe"]),
            "scan_steps_mean": float(np.mean([m.stats["scan_steps_mean"] for m in updates])) if updates else 0.0,
        })
        finished = system.finished
        ev = {"trajectory": {"missing": "--pose-source groundtruth: the poses are the ground truth"},
              "depth": evaluate_keyframes(finished, system.pose_source.metric)}
        named = {"estimate": poses[:, :3]}
        if not system.pose_source.metric:  # ground-truth poses need no trajectory evaluation
            ev["trajectory"], named = _evaluate_trajectory(sequence, stamps, poses, "sim3")
        heat = system.depth.pipe.read_heat()
        stats["map_updates"] = [m.as_json() for m in system.map_records]
        result = {"summary": summary, "eval": ev}
        track_title = "tracking time per frame"

    from .backend import backend_summary, loop_edge_curve
    summary.update(backend_summary(system))
    backend = getattr(system, "backend", None)
    if backend is not None:
        stats["backend"] = backend.stats.as_json()
        stats["relocalisations"] = system.relocalisations
        stats["reactivations"] = system.reactivations
        # keyframes.txt keeps its TUM columns; the optimised Sim(3) scale is here
        stats["keyframe_poses_sim3"] = [
            {"id": kf.id, "t": [float(v) for v in kf.pose.t],
             "q": [float(v) for v in tum_row(kf.pose)[3:]], "scale": float(kf.pose.s)}
            for kf in system.store]
        loops = loop_edge_curve(system, ev.get("trajectory") if isinstance(ev, dict) else None)
        if loops is not None:
            named = {**named, "loop edges": loops}

    with staged_outputs(out_dir, replaces=OUTPUT_NAMES) as stage:
        write_tum_trajectory(stage / "trajectory.txt", stamps, poses)
        if backend is not None:
            backend.graph.write_graph(stage / "graph.txt")
        if system.finished:
            from .pointcloud import write_ply
            write_ply(stage / "map.ply", system.finished, camera=system.camera)
        if maps:
            write_keyframe_list(stage / "keyframes.txt",
                                [(kf.id, kf.timestamp, np.array(tum_row(kf.pose))) for kf in finished])
            for kf in finished:
                write_keyframe(stage / "keyframes", kf.id, kf.idepth, kf.var, kf.image,
                               metric=system.pose_source.metric)
            plots.plot_scan_heatmap(stage / "scan_heatmap.png", heat)
            if updates:
                plots.plot_series(stage / "mapping_ms.png", [m.frame_index for m in updates],
                                  {"keyframe update (observe, fill, regularise, setDepth)":
                                   [m.ms for m in updates]}, "mapping time per keyframe update",
                                  "frame (the reference frame of the update)", "time [ms]")
        metric_view = system.pose_source.metric or not maps or "ground truth" in named
        plots.plot_trajectories(stage / "trajectory.png", named, "trajectory (top view)",
                                unit="m" if metric_view else "map units")
        plots.plot_series(stage / "tracking_ms.png", [r.index for r in records],
                          {"tracking (LM iterations)": [r.track_ms if r.evaluations else np.nan
                                                        for r in records],
                           "image pyramid": [r.pyramid_ms for r in records]},
                          track_title, "frame", "time [ms]")
        write_json(stage / "eval.json", ev)
        write_json(stage / "stats.json", stats)
    return result
