"""``lsdflow bench --what system [SEQ] --json``: the whole system, lock-step and real time.

Without SEQ a 640x480 'loop' sequence is rendered once (lsdflow.synth, one lap of
LOOP_PERIOD_S seconds at 30 frames/s; cached under the system temp folder). One untimed warm-up
pass over the first frames compiles the kernels; then

* a lock-step run (``fps_lockstep``: frames / wall time, reading included);
* a real-time run fed unpaced (the next frame as soon as tracking is free, the back end in its own
  thread): ``fps_realtime`` is the camera rate the system sustains, ``mapped_share_realtime`` the
  share of frames mapping handled at that rate, ``latency_ms_*_realtime`` from a frame's hand-over
  to its pose.

Beside wall-clock rates, each run reports the process's CPU time per frame (``time.process_time``:
every thread, PoCL's worker threads included) and the cores it kept busy on average
(``cpu_cores_*`` = CPU time / wall time): on the project's 2-core machine a rate of F frames/s
needs at most 2000 / F CPU ms per frame, which is what bounds real-time mode
(docs/performance.md, "System speed"). Numbers are printed, never asserted in tests.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np


def default_loop_sequence(width: int = 640, height: int = 480, fps: float = 30.0) -> Path:
    from .synth import LOOP_PERIOD_S, render_sequence

    frames = int(round(LOOP_PERIOD_S * fps)) + 1
    path = Path(tempfile.gettempdir()) / f"lsdflow-bench-loop-{frames}f-{width}x{height}"
    if not (path / "rgb.txt").is_file():
        render_sequence(path, frames=frames, motion="loop", seed=0, width=width, height=height,
                        fps=fps, overwrite=True)
    return path


def _median(values) -> float | None:
    a = np.asarray(list(values), np.float64)
    return float(np.median(a)) if a.size else None


def bench_system(args, rt, tracking_params: dict, mapping_params: dict) -> dict:
    from .datasets import open_sequence, reader_options
    from .system import build_system
    from .threads import run_lockstep, run_realtime

    path = args.sequence if args.sequence is not None else default_loop_sequence()
    seq = open_sequence(path, max_frames=args.max_frames, **reader_options(args))
    depth_source = getattr(args, "depth_source", None) or "mapping"

    def system(threaded: bool):
        return build_system(rt, seq.camera, "track", depth_source, tracking_params=tracking_params,
                            mapping_params=mapping_params if depth_source == "mapping" else None,
                            threaded=threaded)

    warm = system(False)
    for i in range(min(8, len(seq))):
        warm.process(seq[i])
    warm.close()

    lock = system(False)
    c0 = time.process_time()
    t_lock = run_lockstep(lock, seq)
    cpu_lock = time.process_time() - c0
    real = system(True)
    c0 = time.process_time()
    t_real = run_realtime(real, seq, paced=False)
    cpu_real = time.process_time() - c0

    def loop_gap(s):
        """The start-end gap of the final trajectory in metres: in monocular mode the estimate's
        scale is arbitrary, so it is scaled by the Sim(3) alignment to the ground truth (as the
        demo's loop line does); None without ground truth."""
        stamps, poses = s.store.trajectory()
        gap = float(np.linalg.norm(poses[-1, :3] - poses[0, :3]))
        if not getattr(seq, "has_groundtruth", False):
            return None
        from .evaluate import ate
        gt_stamps, gt_poses = seq.groundtruth()
        scale = ate(stamps, poses, gt_stamps, gt_poses, align="sim3")["scale"]
        return gap * scale

    bs = lock.backend.stats if lock.backend is not None else None
    updates = [m.ms for m in lock.map_records if m.kind == "update"]
    tracked = [r for r in lock.records if r.evaluations]
    real_tracked = [r for r in real.records if r.evaluations]
    real_updates = [m for m in real.map_records if m.kind == "update"]
    cam = seq.camera
    return {
        "what": "system",
        "device": rt.name,
        "sequence": str(path),
        "input_size": f"{cam.width}x{cam.height}",
        "frames": len(seq),
        "depth_source": depth_source,
        "fps_lockstep": t_lock.as_json()["fps"],
        "fps_realtime": t_real.as_json()["fps"],
        "mapped_share_realtime": len(real_updates) / max(len(real_tracked), 1),
        "latency_ms_median_realtime": t_real.as_json().get("latency_ms_median"),
        "latency_ms_p99_realtime": t_real.as_json().get("latency_ms_p99"),
        "latency_ms_median_lockstep": t_lock.as_json().get("latency_ms_median"),
        "latency_ms_p99_lockstep": t_lock.as_json().get("latency_ms_p99"),
        "track_ms_median": _median(r.track_ms for r in tracked),
        "pyramid_ms_median": _median(r.pyramid_ms for r in lock.records),
        "map_ms_median": _median(updates),
        "keyframe_change_ms_median": _median(m.ms for m in lock.map_records if m.kind == "keyframe"),
        "constraint_ms_median": _median(bs.search_ms) if bs else None,
        "optimize_ms_median": _median(bs.optimize_ms) if bs else None,
        "edges_tried": bs.edges_tried if bs else 0,
        "edges_accepted": bs.edges_accepted if bs else 0,
        "loop_edges": bs.loop_edges if bs else 0,
        "keyframes": len(lock.store),
        "lost_frames_lockstep": sum(r.lost for r in lock.records),
        "lost_frames_realtime": sum(r.lost for r in real.records),
        "reader_busy_s_lockstep": t_lock.read_s,
        "reader_busy_s_realtime": t_real.read_s,
        "cpu_ms_per_frame_lockstep": cpu_lock * 1e3 / max(t_lock.processed, 1),
        "cpu_ms_per_frame_realtime": cpu_real * 1e3 / max(t_real.processed, 1),
        "cpu_cores_lockstep": cpu_lock / t_lock.wall_s if t_lock.wall_s > 0 else None,
        "cpu_cores_realtime": cpu_real / t_real.wall_s if t_real.wall_s > 0 else None,
        "mapping_dropped_realtime": getattr(real.depth_source, "dropped", 0),
        "start_end_gap_m_lockstep": loop_gap(lock),
    }
