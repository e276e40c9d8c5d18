"""The run loop's threads and what they take off the tracking path (host/threads.py, issue 9):

* the reader thread decodes and undistorts ahead and keeps the uint8 image the device pyramid
  uploads; a lock-step run through the reader gives exactly the poses of a plain loop over the
  frames (so outputs did not change), run after run;
* a monocular run decodes the depth images of its keyframes only (for the depth error), the
  values as an eager read gives them; the dataset depth source decodes every frame's, in the
  reader thread; a keyframe's unreadable depth image is still one error line;
* real-time mode (three threads) runs and gives every frame a pose line, in both depth modes;
* the system bench reports its rates and CPU per frame.

One rendered 24-frame loop at 160x128, shared by the tests.
"""
from __future__ import annotations

import copy
import pickle
import shutil

import cv2
import numpy as np
import pytest

from lsdflow.datasets import open_sequence
from lsdflow.datasets import tum as tum_module
from lsdflow.pyramid import FramePyramid
from lsdflow.synth import render_sequence
from lsdflow.system import build_system
from lsdflow.threads import reader_for, run_lockstep, run_realtime

FRAMES = 24


@pytest.fixture(scope="module")
def runtime():
    from lsdflow.opencl import Runtime
    return Runtime()


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    return render_sequence(tmp_path_factory.mktemp("threads") / "seq", frames=FRAMES, motion="loop",
                           width=160, height=128, fps=15.0)


def _poses(system):
    stamps, poses = system.store.trajectory()
    kfs = np.array([np.r_[np.ravel(kf.pose.R), kf.pose.t, kf.pose.s] for kf in system.store])
    return stamps, poses, kfs


def test_depth_is_decoded_on_first_read_with_the_eager_values(seq_dir):
    seq = open_sequence(seq_dir)
    f = seq[5]
    assert not f.depth_loaded
    raw = cv2.imread(str(seq._depth[5]), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(f.depth, raw.astype(np.float32) / np.float32(5000.0))
    assert f.depth_loaded and f.depth.dtype == np.float32
    assert f.grey is not None and np.array_equal(f.grey.astype(np.float32), f.image)
    g = seq[6]      # a frame still holding its depth loader pickles and copies with its depth
    for h in (pickle.loads(pickle.dumps(g)), copy.deepcopy(g)):
        assert h.depth_loaded and np.array_equal(h.depth, seq[6].depth)
        assert h.grey is None or np.array_equal(h.grey.astype(np.float32), h.image)


def test_pyramid_from_the_kept_grey_image_is_the_float_images(runtime, seq_dir):
    f = open_sequence(seq_dir, max_frames=1)[0]
    a = FramePyramid.for_frame(runtime, f, True)
    b = FramePyramid(runtime, f.camera, fixed_point=True).load(f.image)
    for level in range(a.levels):
        assert np.array_equal(a.host_image(level), b.host_image(level))
        assert np.array_equal(a.host_fixed(level), b.host_fixed(level))


def test_lockstep_through_the_reader_gives_the_plain_loops_poses_and_only_keyframe_depth(
        runtime, seq_dir, monkeypatch):
    decoded = []
    read_image = tum_module.read_image

    def counting(path, flags=cv2.IMREAD_GRAYSCALE):
        if flags == cv2.IMREAD_UNCHANGED:
            decoded.append(str(path))
        return read_image(path, flags)

    seq = open_sequence(seq_dir)
    plain = build_system(runtime, seq.camera, "track", "mapping", backend=False)
    for i in range(len(seq)):
        plain.process(seq[i])
    plain.close()
    loads = []
    load = FramePyramid.load

    def dtype_of(self, image):
        loads.append(np.asarray(image).dtype)
        return load(self, image)

    monkeypatch.setattr(tum_module, "read_image", counting)
    monkeypatch.setattr(FramePyramid, "load", dtype_of)
    runs = []
    for _ in range(2):
        decoded.clear()
        loads.clear()
        system = build_system(runtime, seq.camera, "track", "mapping", backend=False)
        run_lockstep(system, seq)
        assert loads == [np.uint8] * FRAMES     # the reader's uint8 image: no conversion
        runs.append(system)
        kf_depth = {str(seq._depth[kf.frame_index]) for kf in system.store}
        assert len(system.store) >= 2 and sorted(set(decoded)) == sorted(kf_depth)
        for kf in system.store:   # the keyframes' ground-truth depth, as an eager read gives it
            raw = cv2.imread(str(seq._depth[kf.frame_index]), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(kf.depth_gt, raw.astype(np.float32) / np.float32(5000.0))
    for system in runs:
        for a, b in zip(_poses(plain), _poses(system)):
            assert np.array_equal(a, b)


def test_dataset_depth_is_decoded_in_the_reader_thread(runtime, seq_dir):
    seq = open_sequence(seq_dir, max_frames=3)
    system = build_system(runtime, seq.camera, "track", "dataset", backend=False)
    reader = reader_for(system, seq)
    try:
        assert reader.with_depth
        assert all(f.depth_loaded and f.depth is not None for f in reader)
    finally:
        reader.close()
    mono = build_system(runtime, seq.camera, "track", "mapping", backend=False)
    r = reader_for(mono, seq)
    r.close()
    assert not r.with_depth


@pytest.mark.parametrize("depth_source", ["mapping", "dataset"])
def test_realtime_gives_every_frame_a_pose_line(runtime, seq_dir, depth_source):
    seq = open_sequence(seq_dir)
    system = build_system(runtime, seq.camera, "track", depth_source, threaded=True)
    timing = run_realtime(system, seq, paced=False)
    assert timing.processed == FRAMES and timing.dropped == 0
    assert len(system.store.frames) == FRAMES and len(system.records) == FRAMES
    stamps, poses = system.store.trajectory()
    assert len(stamps) == FRAMES and np.all(np.isfinite(poses))
    assert not any(r.lost for r in system.records)
    if depth_source == "mapping":
        assert sum(m.kind == "update" for m in system.map_records) > 0


@pytest.mark.parametrize("extra", [(), ("--realtime",)])
def test_a_keyframes_unreadable_depth_image_is_one_error_line(seq_dir, tmp_path, capfd, extra):
    from lsdflow.cli import main

    seq = tmp_path / "s"
    shutil.copytree(seq_dir, seq)
    first = sorted((seq / "depth").glob("*.png"))[0]    # frame 0's: the first keyframe's
    first.write_bytes(first.read_bytes()[:100])
    out = tmp_path / "out"
    rc = main(["run", str(seq), "--out", str(out), "--quiet", "--max-frames", "4", *extra])
    cap = capfd.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert rc == 2 and not out.exists() and "Traceback" not in cap.err
    assert len(lines) == 1 and lines[0].startswith("lsdflow: error: ") and first.name in lines[0]
    assert "libpng" not in lines[0]



def test_system_bench_reports_rates_and_cpu_per_frame(seq_dir, capsys):
    import json

    from lsdflow.cli import main

    assert main(["bench", "--what", "system", str(seq_dir), "--max-frames", "12", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for mode in ("lockstep", "realtime"):
        assert out[f"fps_{mode}"] > 0 and out[f"cpu_ms_per_frame_{mode}"] > 0
        assert out[f"cpu_cores_{mode}"] > 0
    assert 0 < out["mapped_share_realtime"] <= 1 and out["frames"] == 12
    assert out["latency_ms_p99_realtime"] >= out["latency_ms_median_realtime"]
    # the start-end gap in metres (the monocular estimate scaled by its Sim(3) alignment): close
    # to the ground truth's own start-end distance over these 12 frames, not in the map's units
    seq = open_sequence(seq_dir, max_frames=12)
    gt = seq.groundtruth_for(np.array([seq[0].timestamp, seq[11].timestamp]))
    d_gt = float(np.linalg.norm(gt[1, :3] - gt[0, :3]))
    assert abs(out["start_end_gap_m_lockstep"] - d_gt) < 0.25 * d_gt
