"""The SLAM back end in the system (host/backend.py, host/system.py, host/threads.py) on one
rendered loop: lsdflow.synth 'loop' motion (a 0.4 m circle, 2.55 m of path, back at the start),
320x240, 15 frames/s, 121 frames (one lap), rendered once for the module.

* the loop closes: with the pose graph the start-end gap after the final optimisation is small
  (monocular and with dataset depth), and constraint edges back to keyframe 0 were accepted;
* relocalisation: 10 black frames (a blackout) after the initialisation phase; tracking is lost
  during them, resumes within 5 frames of the blackout's end on a known keyframe, and the poses
  after it agree with the ground truth; one pose line per frame, the lost ones flagged;
* two lock-step runs give byte-identical outputs (trajectory, keyframes, graph, map).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lsdflow.datasets import open_sequence
from lsdflow.evaluate import evaluate_trajectory
from lsdflow.lie import Sim3
from lsdflow.synth import render_sequence
from lsdflow.system import build_system
from lsdflow.threads import run_lockstep

FRAMES = 121
#: monocular start-end gap (metres, after Sim(3) alignment to the ground truth): measured
#: 20.9 mm with the loop closed and one edge per accepted test (21.7 mm with both directions'
#: edges; 68 mm with min_index 1, no edge to keyframe 0; 81 mm without the back end) on
#: 2026-12-17 (AMD EPYC, PoCL 3.0); bound 1.4x
MONO_GAP_MAX_M = 0.029
#: dataset depth: measured gap 0.63 mm, ATE 2.40 mm (0.094 % of 2.55 m); bounds ~1.4x
RGBD_GAP_MAX_M = 0.0009
RGBD_ATE_MAX_M = 0.0034
#: blackout: frames BLACK_FROM .. BLACK_FROM + 9 are black
BLACK_FROM = 85
#: poses after the blackout (tracked again) against the ground truth, dataset depth, 
#: (world = the first camera): measured max 4.8 mm on 2026-12-17 (AMD EPYC, PoCL 3.0); bound 1.4x
AFTER_BLACKOUT_ERR_MAX_M = 0.0068
#: re-activated keyframe 1, frames 12..21 shown again: their positions against the first pass's
#: (map units, ~metres here): measured max 6.9 mm on 2026-12-17 (AMD EPYC, PoCL 3.0); bound 1.4x
REACTIVATED_POSE_GAP_MAX = 0.0097


@pytest.fixture(scope="module")
def runtime():
    from lsdflow.opencl import Runtime
    return Runtime()


@pytest.fixture(scope="module")
def loop_seq(tmp_path_factory):
    path = tmp_path_factory.mktemp("loop") / "seq"
    render_sequence(path, frames=FRAMES, motion="loop", width=320, height=240, fps=15.0)
    return open_sequence(path)


def _run(runtime, seq, depth_source, **kw):
    system = build_system(runtime, seq.camera, "track", depth_source, **kw)
    for i in range(len(seq)):
        system.process(seq[i])
    system.close()
    return system


def _gap_and_ate(system, seq, align):
    stamps, poses = system.store.trajectory()
    gt = seq.groundtruth_for(stamps)
    ev = evaluate_trajectory(stamps, poses, stamps, gt, align=align)
    s = ev.get("ate_scale", 1.0) if align == "sim3" else 1.0
    gap = float(np.linalg.norm(poses[-1, :3] - poses[0, :3])) * s
    return gap, ev["ate_rmse"]


def test_monocular_loop_closes(runtime, loop_seq):
    system = _run(runtime, loop_seq, "mapping")
    gap, _ = _gap_and_ate(system, loop_seq, "sim3")
    assert gap < MONO_GAP_MAX_M
    edges = system.backend.graph.edges()
    last = max(k.id for k in system.store)
    assert any(e.kind == "constraint" and {e.a, e.b} == {0, last} for e in edges), \
        "the last keyframe is joined to the first by a loop edge"
    st = system.backend.stats
    assert st.edges_accepted <= st.edges_tried and st.loop_edges > 0
    assert not any(r.lost for r in system.records)
    # one edge per accepted test (the better-informed direction), the parent fallback aside
    assert len(edges) == st.edges_accepted + st.parent_fallbacks
    # stats.json's diagnosis: every edge's chi2, every keyframe's first and optimised pose
    assert [(d["a"], d["b"]) for d in st.edges] == [(e.a, e.b) for e in edges]
    assert all(d["chi2"] >= 0.0 for d in st.edges)
    assert [d["id"] for d in st.keyframe_poses] == system.backend.graph.keyframe_ids()
    assert any(d["initial"] != d["optimised"] for d in st.keyframe_poses), "the graph moved them"


@pytest.fixture(scope="module")
def rgbd_run(runtime, loop_seq):
    return _run(runtime, loop_seq, "dataset")


def test_rgbd_loop_closes_with_the_scale_held(rgbd_run, loop_seq):
    system = rgbd_run
    gap, ate = _gap_and_ate(system, loop_seq, "se3")
    assert gap < RGBD_GAP_MAX_M and ate < RGBD_ATE_MAX_M
    assert all(abs(kf.pose.s - 1.0) < 1e-9 for kf in system.store), "scale held at 1"


def test_relocalisation_after_a_blackout(runtime, loop_seq):
    def frame(i):
        f = loop_seq[i]
        if BLACK_FROM <= i < BLACK_FROM + 10:
            return dataclasses.replace(f, image=np.zeros_like(f.image))
        return f

    system = build_system(runtime, loop_seq.camera, "track", "dataset")
    for i in range(len(loop_seq)):
        system.process(frame(i))
    system.close()
    recs = system.records
    assert len(system.store.frames) == len(loop_seq) == len(recs), "one pose line per frame"
    lost = [r.index for r in recs if r.lost]
    assert lost and min(lost) >= BLACK_FROM, "lost only once the blackout starts"
    end = BLACK_FROM + 10
    assert max(lost) < end + 5, "tracking resumes within 5 frames of the blackout's end"
    assert system.relocalisations and system.relocalisations[0]["frame"] < end + 5
    stamps, poses = system.store.trajectory()
    gt = loop_seq.groundtruth_for(stamps)
    after = np.arange(max(lost) + 1, len(recs))
    err = np.linalg.norm(poses[after, :3] - gt[after, :3], axis=1)  # world = first camera, metric
    assert err.max() < AFTER_BLACKOUT_ERR_MAX_M


def test_two_lockstep_runs_write_identical_outputs(runtime, loop_seq, tmp_path):
    from lsdflow.outputs import write_outputs

    class Prefix:   # the first 40 frames (two keyframe changes, constraint tests, optimisation)
        def __init__(self, seq):
            self.seq = seq
            self.camera = seq.camera
            self.has_groundtruth = seq.has_groundtruth

        def __len__(self):
            return 40

        def __getitem__(self, i):
            return self.seq[i]

        def groundtruth_for(self, stamps):
            return self.seq.groundtruth_for(stamps)

    outs, systems = [], []
    for k in range(3):
        system = build_system(runtime, loop_seq.camera, "track", "mapping")
        assert system.backend.overlap, "lock-step overlaps the constraint search by default"
        if k == 2:      # the same back end without the overlap: every search ends where it starts
            from lsdflow.backend import Backend
            system.backend = Backend(runtime, loop_seq.camera, system.tracking.compute_units,
                                     system.tracking.unroll, min_index=0, overlap=False,
                                     tracking=system.tracking)
        run_lockstep(system, Prefix(loop_seq))
        assert system.backend.stats.edges_tried > 0
        out = tmp_path / f"run{k}"
        write_outputs(out, system, Prefix(loop_seq), {"run": 0}, 1.0)
        outs.append(out)
        systems.append(system)
    for name in ("trajectory.txt", "keyframes.txt", "graph.txt", "map.ply"):
        a, b = (o / name for o in outs[:2])
        assert a.read_bytes() == b.read_bytes(), name
    # overlapped (results applied one keyframe later) against serial: the same edges and, up to
    # rounding (a vertex's first guess is composed from poses applied at other times), poses
    ov, serial = (s.backend.graph for s in (systems[0], systems[2]))
    assert [(e.a, e.b, e.kind) for e in ov.edges()] == [(e.a, e.b, e.kind) for e in serial.edges()]
    for k, T in serial.poses().items():
        U = ov.pose(k)
        assert np.allclose(U.matrix(), T.matrix(), rtol=0, atol=1e-9), k
    assert (outs[0] / "trajectory.txt").read_bytes() == (outs[2] / "trajectory.txt").read_bytes()


def test_realtime_threads_track_map_and_optimise(runtime, loop_seq):
    """Real-time mode, fed unpaced (every frame, as soon as tracking is free): the mapping and
    the constraint/optimisation threads keep up well enough that no frame is lost, the map is
    updated and keyframes change, and the graph gets its edges (timing-dependent, so only these
    robust facts are checked, not poses)."""
    from lsdflow.threads import run_realtime

    class Prefix:
        camera = loop_seq.camera

        def __len__(self):
            return 60

        def __getitem__(self, i):
            return loop_seq[i]

    system = build_system(runtime, loop_seq.camera, "track", "mapping", threaded=True)
    timing = run_realtime(system, Prefix(), paced=False)
    assert timing.processed == 60 and timing.dropped == 0
    assert not any(r.lost for r in system.records)
    assert sum(m.kind == "update" for m in system.map_records) > 5
    assert len(system.store) >= 2 and system.backend.stats.edges_tried >= 1
    assert len(system.store.frames) == 60


def test_alignment_information_is_of_a_left_step_of_T_so_a_right_one_of_the_measurement(
        runtime, rgbd_run):
    """The pose graph takes align_sim3's information as that of a RIGHT perturbation of the
    measurement M = T^-1 (posegraph ``tangent="right"``): the LM loop steps T (A -> B) on the
    LEFT, T <- exp(d) T, so M <- M exp(-d). Checked on a real alignment of two rendered
    keyframes, along the scale axis sigma (the 7th of lsdflow's (v, w, sigma)), where left and
    right steps differ most (a left step also scales the translation) and the summed weighted
    error is smooth enough for a second difference: it matches d^2 H_77 for the left step of T and
    is far off for the right step. Measured at level 2 on 2026-12-17 (AMD EPYC, PoCL 3.0), for
    |d| = 0.5 and 2 / sqrt(H_77): ratio 1.06 and 0.81 (left), 10.2 and 14.6 (right). Along the
    other axes the error is too rough at such small steps (the depth residual reads the target at
    the ROUNDED pixel, facts 5) for a second difference to mean anything."""
    from lsdflow.sim3.align import Sim3DeviceEvaluator, align_sim3, pipeline_for

    system = rgbd_run
    a, b = [kf for kf in system.store][:2]
    ra, rb = system.backend.references[a.id], system.backend.references[b.id]
    out = align_sim3(runtime, ra, rb, b.pose.inverse() @ a.pose, max_level=4, min_level=2)
    assert not out.diverged
    h = float(out.information[6, 6])
    ev = Sim3DeviceEvaluator(pipeline_for(runtime), ra, rb)

    def total(T):
        r = ev.evaluate(2, T.R, T.t, T.s)
        return r.error * (r.n_in + r.n_depth)

    e0 = total(out.T)
    for k in (0.5, 2.0):
        d = np.zeros(7)
        d[6] = k / np.sqrt(h)
        left = 0.5 * (total(Sim3.exp(d) @ out.T) + total(Sim3.exp(-d) @ out.T) - 2.0 * e0)
        right = 0.5 * (total(out.T @ Sim3.exp(d)) + total(out.T @ Sim3.exp(-d)) - 2.0 * e0)
        assert 0.55 < left / (d[6] ** 2 * h) < 1.5
        assert right / (d[6] ** 2 * h) > 3.0


def test_reactivated_old_keyframe_is_tracked_and_mapped_again(runtime, loop_seq):
    """Facts 8.6 setFromExistingKF through the system (monocular): after 50 frames keyframe 1 is
    re-activated and the images of frames 12..21 are shown again (as new frames): they track on
    keyframe 1 (not lost), their poses repeat the first pass's, the mapping core updates
    keyframe 1 again, and a later keyframe is made with keyframe 1 as its parent."""
    from lsdflow.lie import SE3

    system = build_system(runtime, loop_seq.camera, "track", "mapping")
    for i in range(50):
        system.process(loop_seq[i])
    kf1 = system.store.keyframe(1)
    assert kf1.finished and kf1 is not system.keyframe
    system.backend.sync()   # the overlapped search's poses, so `first` is in the graph's state
    system._apply_backend_poses()
    first = {j: system.store.world_pose(j) for j in range(12, 22)}
    again = dataclasses.replace(loop_seq[kf1.frame_index], index=50,
                                timestamp=loop_seq[50].timestamp)
    system._reactivate(kf1, (kf1.pose.inverse() @ system.store.world_pose(kf1.frame_index)).to_se3())
    assert system.keyframe is kf1 and not kf1.finished
    n_kf = len(system.store)
    recs = [system.process(again)]
    for k, j in enumerate(range(12, 22)):
        f = dataclasses.replace(loop_seq[j], index=51 + k, timestamp=loop_seq[51 + k].timestamp)
        recs.append(system.process(f))
    assert not any(r.lost for r in recs)
    assert any(m.kind == "reactivate" and m.keyframe_id == 1 for m in system.map_records)
    assert sum(m.kind == "update" and m.keyframe_id == 1 for m in system.map_records) > 5
    for k, j in enumerate(range(12, 22)):
        gap = np.linalg.norm(system.store.world_pose(51 + k).t - first[j].t)
        assert gap < REACTIVATED_POSE_GAP_MAX, (j, gap)
    for i in range(61, 80):
        system.process(dataclasses.replace(loop_seq[i - 40], index=i,
                                           timestamp=loop_seq[i].timestamp))
    system.close()
    later = [kf for kf in system.store if kf.id >= n_kf]
    assert later and later[0].parent_id == 1


def test_realtime_bad_input_is_one_line_and_writes_nothing(loop_seq, tmp_path, capsys):
    """A missing image mid-sequence in real-time mode (read in the reader thread, with the mapping
    and back-end threads running): one line ``lsdflow: error: ...``, exit 2, no output folder."""
    import shutil
    from lsdflow.cli import main

    seq_dir = tmp_path / "seq"
    shutil.copytree(loop_seq.path, seq_dir)
    missing = sorted((seq_dir / "rgb").glob("*.png"))[8]
    missing.unlink()
    out = tmp_path / "out"
    rc = main(["run", str(seq_dir), "--out", str(out), "--realtime", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not out.exists()
    assert len(err) == 1 and err[0].startswith("lsdflow: error: ") and missing.name in err[0]
