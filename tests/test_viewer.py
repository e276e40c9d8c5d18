"""The optional rerun viewer (``lsdflow run ... --viewer`` / ``--viewer-save FILE.rrd``).

* Off costs nothing: ``import lsdflow.cli`` and a whole run without the flag do not import rerun
  (a fresh interpreter, so that no other test's import counts).
* The hook does not change outputs: a run with ``--viewer-save`` writes the same trajectory.txt
  and keyframes.txt as one without, byte for byte.
* The recording holds what the viewer is for: read back with rerun's own reader
  (``rerun.chunk.RrdReader``), the entity paths of the frame, the keyframe's inverse depth, the
  trajectory, the camera and every finished keyframe's points exist on the ``frame`` timeline,
  and the points placed by their keyframes' last transforms are the run's map.ply.
* Missing rerun (the import blocked) is one line ``lsdflow: error: --viewer needs rerun: ...``,
  exit 2, before any work; a bad ``--viewer-save`` path too; a failing run leaves no recording.

The sequence: 24 rendered frames at 320x240 of the fast-rotate motion (4 keyframes, so the back
end optimises and moves keyframes while the run goes on). No GUI is ever spawned.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lsdflow.cli import main
from lsdflow.lie import SE3, Sim3
from lsdflow.pointcloud import keyframe_points
from lsdflow.synth import render_sequence
from lsdflow.viewer import (RerunViewer, constraint_segments, idepth_colour, idepth_range,
                            keyframe_cloud, points_need_refresh)

FRAMES = 24
INSTALL_LINE = 'lsdflow: error: --viewer needs rerun: pip install "lsdflow[viewer]"'


def _rerun():
    return pytest.importorskip("rerun", reason="rerun-sdk is not installed (pip install "
                                               "\"lsdflow[viewer]\")")


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    return render_sequence(tmp_path_factory.mktemp("viewer") / "rot24", frames=FRAMES,
                           motion="fast-rotate", width=320, height=240)


@pytest.fixture(scope="module")
def off_run(seq, tmp_path_factory):
    """A run without the viewer in a fresh interpreter; its sys.modules after the run."""
    out = tmp_path_factory.mktemp("viewer") / "off"
    code = ("import sys\n"
            "import lsdflow.cli\n"
            "assert 'rerun' not in sys.modules, 'import lsdflow.cli imported rerun'\n"
            f"rc = lsdflow.cli.main(['run', {str(seq)!r}, '--out', {str(out)!r}, '--quiet'])\n"
            "print('RERUN' if any(m == 'rerun' or m.startswith('rerun.') or m.startswith("
            "'rerun_') for m in sys.modules) else 'NO-RERUN', rc)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return out, p.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def on_run(seq, tmp_path_factory):
    _rerun()
    d = tmp_path_factory.mktemp("viewer")
    rrd = d / "run.rrd"
    assert main(["run", str(seq), "--out", str(d / "on"), "--quiet", "--viewer-save",
                 str(rrd)]) == 0
    return d / "on", rrd


def _chunks(rrd: Path):
    rr = _rerun()
    reader = getattr(getattr(rr, "chunk", None), "RrdReader", None)
    # rerun-sdk >= 0.46 (the viewer extra's floor) has the reader: without it, fail, never skip
    assert reader is not None, (f"rerun {rr.__version__} has no rerun.chunk.RrdReader; the "
                                "viewer extra needs rerun-sdk >= 0.46")
    return list(reader(rrd).stream())


# --- off: no import, no cost --------------------------------------------------------------------
def test_a_run_without_the_viewer_imports_no_rerun(off_run):
    out, line = off_run
    assert line == "NO-RERUN 0"
    assert (out / "trajectory.txt").is_file()


# --- on: the same outputs, and a recording with the expected content ----------------------------
def test_viewer_save_writes_the_same_trajectory_and_keyframes(off_run, on_run):
    off, on = off_run[0], on_run[0]
    for name in ("trajectory.txt", "keyframes.txt"):
        assert (on / name).read_bytes() == (off / name).read_bytes(), name
    assert len((on / "keyframes.txt").read_text().splitlines()) >= 3  # 2+ keyframes, a header


def test_viewer_save_writes_a_recording_with_every_entity(on_run):
    out, rrd = on_run
    assert rrd.stat().st_size > 100_000           # 24 frames, images and depth: megabytes
    assert not list(rrd.parent.glob(f".{rrd.name}.*"))  # the temporary name is gone
    rows: dict[str, int] = {}
    frames: dict[str, set] = {}
    for ch in _chunks(rrd):
        rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.num_rows
        if "frame" in ch.timeline_names:
            frames.setdefault(ch.entity_path, set()).update(
                ch.to_record_batch().column("frame").to_pylist())
    for path in ("/world/camera/image", "/world/camera", "/world/trajectory", "/keyframe/idepth",
                 "/plots/track_ms"):
        assert frames.get(path) == set(range(FRAMES)), path
    kf_ids = [int(line.split()[0]) for line in (out / "keyframes.txt").read_text().splitlines()
              if not line.startswith("#")]
    for k in kf_ids:
        for part in ("", "/points", "/frustum"):
            assert rows.get(f"/world/keyframes/{k}{part}", 0) >= 1, (k, part)
    # the back end moved a keyframe after it was first shown: its transform was logged again
    assert max(rows[f"/world/keyframes/{k}"] for k in kf_ids) >= 2
    assert "/world/graph/constraints" in rows
    import json
    v = json.loads((out / "stats.json").read_text())["run"]["viewer"]
    assert v["frames"] == FRAMES and v["frames_skipped"] == 0 and not v["threaded"]
    assert v["hook_ms_total"] > 0 and v["logging_ms_total"] > 0


def test_recorded_points_in_world_coordinates_are_map_ply(on_run):
    out, rrd = on_run
    points, transforms = {}, {}
    for ch in _chunks(rrd):
        parts = ch.entity_path.strip("/").split("/")
        if parts[:2] != ["world", "keyframes"]:
            continue
        rb = ch.to_record_batch()
        k = int(parts[2])
        if len(parts) == 4 and parts[3] == "points":
            points[k] = np.array(rb.column("Points3D:positions").to_pylist()[-1],
                                 np.float64).reshape(-1, 3)
        elif len(parts) == 3:
            for f, t, m in zip(rb.column("frame").to_pylist(),
                               rb.column("Transform3D:translation").to_pylist(),
                               rb.column("Transform3D:mat3x3").to_pylist()):
                if k not in transforms or f >= transforms[k][0]:
                    transforms[k] = (f, np.array(t[0]), np.array(m[0]).reshape(3, 3).T)
    world = np.concatenate([points[k] @ transforms[k][2].T + transforms[k][1]
                            for k in sorted(points)])
    data = (out / "map.ply").read_bytes()
    head, body = data.split(b"end_header\n", 1)
    ply = np.frombuffer(body, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("c", "u1", 3)]))
    ref = np.stack([ply["x"], ply["y"], ply["z"]], axis=1).astype(np.float64)
    assert len(ref) >= 500 and world.shape == ref.shape  # 4895 points measured
    assert np.allclose(world, ref, rtol=1e-5, atol=1e-5 * np.abs(ref).max())


def test_the_last_trajectory_logged_is_trajectory_txt(on_run):
    out, rrd = on_run
    last = None
    for ch in _chunks(rrd):
        if ch.entity_path == "/world/trajectory":
            rb = ch.to_record_batch()
            rows = sorted(zip(rb.column("frame").to_pylist(),
                              rb.column("LineStrips3D:strips").to_pylist()), key=lambda r: r[0])
            if last is None or rows[-1][0] >= last[0]:
                last = rows[-1]
    strip = np.array(last[1][0], np.float64)
    ref = np.array([[float(v) for v in line.split()[1:4]] for line in
                    (out / "trajectory.txt").read_text().splitlines() if line[0] != "#"])
    assert strip.shape == ref.shape == (FRAMES, 3)
    # the final optimised poses; float32 in the recording, %.6g-ish text in trajectory.txt
    assert np.allclose(strip, ref, rtol=1e-5, atol=1e-6)


def test_realtime_mode_feeds_the_viewer_too(seq, tmp_path):
    _rerun()
    rrd = tmp_path / "new" / "rt.rrd"       # a folder that does not exist yet is made
    assert main(["run", str(seq), "--out", str(tmp_path / "rt"), "--quiet", "--realtime",
                 "--max-frames", "8", "--viewer-save", str(rrd)]) == 0
    seen = {ch.entity_path for ch in _chunks(rrd)}
    assert {"/world/camera/image", "/world/trajectory", "/world/keyframes/0/points"} <= seen
    import json
    assert json.loads((tmp_path / "rt" / "stats.json").read_text())["run"]["viewer"]["threaded"]


def test_realtime_mode_with_frames_already_waiting_at_the_start(seq, tmp_path):
    """Found while testing the viewer's real-time hook on a loaded machine: when more frames
    had arrived than the first when tracking took its first one, the real-time loop dropped the
    first frame before the map existed (system.skip: AttributeError). Frames a microsecond
    apart make that certain: the first is tracked, the waiting ones are dropped after it."""
    import shutil

    burst = tmp_path / "burst"
    shutil.copytree(seq, burst)
    lines = (burst / "rgb.txt").read_text().splitlines()
    body = [ln for ln in lines if not ln.startswith("#")]
    (burst / "rgb.txt").write_text("\n".join(
        [ln for ln in lines if ln.startswith("#")]
        + [f"{1e9 + k * 1e-6:.6f} {ln.split()[1]}" for k, ln in enumerate(body)]) + "\n")
    out = tmp_path / "o"
    assert main(["run", str(burst), "--out", str(out), "--quiet", "--realtime", "--no-backend",
                 "--max-frames", "6"]) == 0
    traj = [ln for ln in (out / "trajectory.txt").read_text().splitlines() if ln[0] != "#"]
    assert len(traj) == 6     # one line per input frame, the dropped ones included


def test_a_logging_thread_behind_skips_frame_images_never_keyframes(seq, tmp_path, monkeypatch):
    _rerun()
    import threading

    release = threading.Event()
    log, close = RerunViewer._log, RerunViewer.on_close

    def held_log(self, snap):
        release.wait(timeout=300)   # the logging thread is stuck until the run's end
        log(self, snap)

    def on_close(self, system):
        release.set()
        close(self, system)

    init = RerunViewer.__init__

    def threaded_init(self, *a, **k):   # the real-time mode's viewer, in a deterministic run
        init(self, *a, **{**k, "threaded": True})

    monkeypatch.setattr(RerunViewer, "__init__", threaded_init)
    monkeypatch.setattr(RerunViewer, "QUEUE_FRAMES", 1)
    monkeypatch.setattr(RerunViewer, "_log", held_log)
    monkeypatch.setattr(RerunViewer, "on_close", on_close)
    rrd = tmp_path / "slow.rrd"
    assert main(["run", str(seq), "--out", str(tmp_path / "o"), "--quiet", "--viewer-save",
                 str(rrd)]) == 0
    import json
    v = json.loads((tmp_path / "o" / "stats.json").read_text())["run"]["viewer"]
    n = v["frames"]
    # the first frame (or the first two) got through, every later one found the queue full
    assert v["threaded"] and n == FRAMES and v["frames_skipped"] in (n - 2, n - 1)
    rows: dict[str, int] = {}
    strips = []
    for ch in _chunks(rrd):
        rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.num_rows
        if ch.entity_path == "/world/trajectory":
            strips += ch.to_record_batch().column("LineStrips3D:strips").to_pylist()
    assert rows["/world/camera/image"] - 1 == n - v["frames_skipped"]  # +1: the pinhole
    assert len(strips[-1][0]) == FRAMES       # the trajectory is complete all the same
    kf_ids = [int(line.split()[0]) for line in
              (tmp_path / "o" / "keyframes.txt").read_text().splitlines() if line[0] != "#"]
    assert len(kf_ids) >= 2 and all(rows.get(f"/world/keyframes/{k}/points") for k in kf_ids)


def test_viewer_spawns_rerun_and_streams_to_it(seq, tmp_path, monkeypatch):
    rr = _rerun()
    calls = []
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda self, **kw: calls.append(kw))
    assert main(["run", str(seq), "--out", str(tmp_path / "o"), "--quiet", "--max-frames", "3",
                 "--viewer"]) == 0
    assert len(calls) == 1      # the viewer was asked for once (here: not started, no GUI)
    import json
    v = json.loads((tmp_path / "o" / "stats.json").read_text())["run"]["viewer"]
    assert v["mode"] == "spawn" and v["frames"] == 3


def test_a_viewer_that_cannot_start_is_one_line(seq, tmp_path, monkeypatch, capfd):
    rr = _rerun()

    def fail(self, **kw):
        raise RuntimeError("no display")

    monkeypatch.setattr(rr.RecordingStream, "spawn", fail)
    rc = main(["run", str(seq), "--out", str(tmp_path / "o"), "--quiet", "--viewer"])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("lsdflow: error: --viewer: cannot start the rerun viewer (no display)")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_failing_run_leaves_no_recording(seq, tmp_path, monkeypatch, capfd):
    _rerun()
    import lsdflow.outputs
    from lsdflow.errors import InputError

    def fail(*a, **k):
        raise InputError("simulated failure while writing the outputs")

    monkeypatch.setattr(lsdflow.outputs, "write_outputs", fail)
    rrd = tmp_path / "rec" / "x.rrd"
    rrd.parent.mkdir()
    assert main(["run", str(seq), "--out", str(tmp_path / "o"), "--quiet", "--max-frames", "3",
                 "--viewer-save", str(rrd)]) == 2
    assert list(rrd.parent.iterdir()) == []
    assert "simulated failure" in capfd.readouterr().err


# --- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize("flag", ["--viewer", "--viewer-save"])
def test_missing_rerun_is_one_line_before_any_work(flag, tmp_path, monkeypatch, capfd):
    for name in [m for m in sys.modules if m == "rerun" or m.startswith("rerun.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rerun", None)   # import rerun -> ImportError
    args = [flag] if flag == "--viewer" else [flag, str(tmp_path / "x.rrd")]
    # a sequence that does not exist: the viewer's error comes first, before any work
    rc = main(["run", str(tmp_path / "no-such-sequence"), "--out", str(tmp_path / "o")] + args)
    err = capfd.readouterr().err.strip()
    assert rc == 2
    assert err == INSTALL_LINE.replace("--viewer", flag, 1)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where, needle", [("folder", "is a folder"), ("in-out", "inside --out"),
                                           ("", "is empty")])
def test_bad_viewer_save_path_is_one_line(where, needle, seq, tmp_path, capfd):
    _rerun()
    out = tmp_path / "o"
    target = {"folder": str(tmp_path), "in-out": str(out / "r.rrd"), "": ""}[where]
    rc = main(["run", str(seq), "--out", str(out), "--viewer-save", target])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("lsdflow: error: --viewer-save")
    assert needle in err[0]
    assert not out.exists()


def test_viewer_and_viewer_save_exclude_each_other(seq, tmp_path, capfd):
    try:  # argparse's refusal: exit 2 (SystemExit, or main's one-line error)
        rc = main(["run", str(seq), "--out", str(tmp_path / "o"), "--viewer", "--viewer-save",
                   str(tmp_path / "x.rrd")])
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    assert "not allowed with" in capfd.readouterr().err
    assert list(tmp_path.iterdir()) == []


# --- what is logged, without rerun ----------------------------------------------------------------
class _Cam:
    width, height, fx, fy, cx, cy = 40, 30, 35.0, 36.0, 19.5, 14.5


class _Kf:
    def __init__(self, pose, rng):
        self.pose = pose
        y, x = np.mgrid[0:30, 0:40]
        self.idepth = (0.6 + 0.004 * x + 0.003 * y + rng.normal(0, 1e-4, (30, 40))).astype(
            np.float32)   # smooth: the 3x3 support test passes except near the holes
        self.idepth[rng.random((30, 40)) < 0.1] = np.nan
        self.var = np.full((30, 40), 1e-5, np.float32)
        self.image = rng.uniform(0, 255, (30, 40)).astype(np.float32)


def test_keyframe_cloud_placed_by_its_transform_is_the_map_ply_point_set():
    rng = np.random.default_rng(3)
    pose = Sim3(SE3.exp([0.0, 0.0, 0.0, 0.3, -0.2, 0.5]).R, [0.4, -1.0, 2.0], 2.5)
    kf = _Kf(pose, rng)
    local, grey = keyframe_cloud(kf, _Cam())
    world, grey_ref = keyframe_points(kf.idepth, kf.var, kf.image, _Cam(), pose)
    assert len(world) > 300   # 432 of the 1064 pixels off the border
    assert np.array_equal(grey, grey_ref)
    assert np.allclose(pose.act(local.astype(np.float64)), world, atol=1e-5)


def test_a_keyframe_cloud_depends_on_the_scale_only_above_ten():
    rng = np.random.default_rng(4)
    kf = _Kf(Sim3(None, [0.1, 0.2, 0.3], 1.0), rng)
    kf.var = (10 ** rng.uniform(-6, -3, kf.var.shape)).astype(np.float32)  # some near the bound
    counts = {}
    for s in (0.2, 1.0, 9.9, 30.0):
        kf.pose = Sim3(None, [0.1, 0.2, 0.3], s)
        local, _ = keyframe_cloud(kf, _Cam())
        world, _ = keyframe_points(kf.idepth, kf.var, kf.image, _Cam(), kf.pose)
        assert np.allclose(kf.pose.act(local.astype(np.float64)), world, atol=1e-4 * s)
        counts[s] = len(local)
    assert counts[0.2] == counts[1.0] == counts[9.9] > counts[30.0]
    assert not points_need_refresh(0.5, 9.0) and points_need_refresh(9.0, 11.0)


def test_idepth_colour_shows_the_grey_image_where_there_is_no_estimate():
    idepth = np.array([[0.0, 0.5, 1.0, 2.0, 3.0, 9.0]], np.float32)
    var = np.array([[1e-3, 1e-3, 1e-3, 1e-3, 1e-3, -1.0]], np.float32)
    grey = np.array([[10, 20, 30, 40, 50, 77.4]], np.float32)
    rgb = idepth_colour(idepth, var, grey, hi=2.0)
    assert rgb.shape == (1, 6, 4) and rgb.dtype == np.uint8
    assert np.all(rgb[..., 3] == 255)                      # opaque
    assert rgb[0, 5].tolist() == [77, 77, 77, 255]         # no estimate: the keyframe's grey
    assert rgb[0, 3].tolist() == rgb[0, 4].tolist()        # clipped at the top of the scale
    assert rgb[0, 0, 2] > rgb[0, 0, 0] and rgb[0, 3, 0] > rgb[0, 3, 2]  # far blue, near red
    assert len({tuple(c) for c in rgb[0, :4]}) == 4        # distinct colours along the scale
    from matplotlib import colormaps
    turbo = np.rint(colormaps["turbo"](np.array([0.0, 0.25, 0.5]))[:, :3] * 255)
    assert np.array_equal(rgb[0, :3, :3], turbo.astype(np.uint8))  # 0, 0.5, 1.0 of 2.0

    class Ref:
        mean_idepth = 0.25

    assert idepth_range(Ref()) == 0.5


def test_constraint_segments_without_a_back_end_are_empty():
    class System:
        backend = None

    assert constraint_segments(System()).shape == (0, 2, 3)
