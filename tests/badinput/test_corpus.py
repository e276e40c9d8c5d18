"""The bad-input corpus of issue 10: every case found by the reliability pass, one test each.

Each case builds its bad input in ``tmp_path`` and runs the command line in-process
(:func:`lsdflow.cli.main`). A user error must end with exit status 2 and exactly one stderr line
``lsdflow: error: ...`` naming the file or field, no traceback, no decoder noise (output is
captured at the file-descriptor level, ``capfd``) and nothing left in ``--out`` (no staging
folder either). A finished run whose evaluation cannot be computed exits 0 with its outputs and
says in eval.json why the metric is missing.

Sequences are rendered small (160x128, 3 frames) so that the whole corpus stays quick.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.cli import main
from lsdflow.io import dumps, remove_stale_stages, write_json
from lsdflow.synth import render_sequence


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """3 rendered frames at 160x128 (TUM RGB-D layout with depth, ground truth, camera.txt)."""
    return render_sequence(tmp_path_factory.mktemp("bad") / "small", frames=3, width=160, height=128)


@pytest.fixture(scope="module")
def static(tmp_path_factory) -> Path:
    """3 frames of a static camera: the trajectory cannot be Sim(3)-aligned."""
    return render_sequence(tmp_path_factory.mktemp("bad") / "static", frames=3, motion="static",
                           width=160, height=128)


def copy_seq(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def run(seq, out, *extra: str) -> int:
    return main(["run", str(seq), "--out", str(out), "--quiet", *extra])


def assert_clean_error(rc: int, capfd, out: Path | None, *needles: str) -> str:
    """Exit 2, one ``lsdflow: error:`` line holding every needle, no traceback, no outputs."""
    cap = capfd.readouterr()
    assert rc == 2, f"exit status {rc}, stderr {cap.err!r}"
    assert "Traceback" not in cap.err + cap.out
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one error line, got {lines!r}"
    assert lines[0].startswith("lsdflow: error: "), lines[0]
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    if out is not None and out.exists():
        left = [p.name for p in out.iterdir()]
        assert not left, f"--out holds {left}"
    return lines[0]


def output_names(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir())


# ------------------------------------------------------------ finished runs that cannot align ----
def test_static_camera_run_exits_0_and_eval_says_why_the_ate_is_missing(static, tmp_path, capfd):
    out = tmp_path / "out"
    assert run(static, out) == 0
    cap = capfd.readouterr()
    assert "Traceback" not in cap.err
    assert {"trajectory.txt", "stats.json", "eval.json", "keyframes.txt"} <= set(output_names(out))
    ev = json.loads((out / "eval.json").read_text())
    assert set(ev) == {"trajectory", "depth"}
    assert "coincide" in ev["trajectory"]["missing"]
    assert ev["depth"]["overall"]["keyframes"] >= 1
    assert "ATE: none" in cap.out  # the terminal summary says so too


def test_run_without_groundtruth_writes_eval_json_saying_so(small, tmp_path):
    seq, out = copy_seq(small, tmp_path / "s"), tmp_path / "out"
    (seq / "groundtruth.txt").unlink()
    assert run(seq, out, "--depth-source", "dataset") == 0
    ev = json.loads((out / "eval.json").read_text())
    assert ev["trajectory"] == {"missing": "the sequence has no ground truth"}
    assert "dataset" in ev["depth"]["missing"]


# ------------------------------------------------------------------------------------ --out ----
def test_empty_out_is_refused(small, tmp_path, capfd, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_clean_error(run(small, ""), capfd, None, "--out is empty")
    assert os.listdir(tmp_path) == []


def test_out_under_proc_is_refused(small, capfd):
    assert_clean_error(run(small, "/proc/lsdflow-out"), capfd, None, "--out /proc/lsdflow-out")


def test_out_name_too_long(small, tmp_path, capfd):
    out = tmp_path / ("x" * 300)
    assert_clean_error(run(small, out), capfd, None, "--out", "file name too long")
    assert os.listdir(tmp_path) == []


def test_out_below_a_file(small, tmp_path, capfd):
    (tmp_path / "f").write_text("a file\n")
    assert_clean_error(run(small, tmp_path / "f" / "out"), capfd, None, "--out", "cannot write")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into read-only folders")
def test_out_in_a_read_only_folder(small, tmp_path, capfd):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert_clean_error(run(small, ro / "out"), capfd, None, "--out", "Permission denied")
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("err", [errno.EACCES, errno.EROFS, errno.EPERM])
def test_out_not_permitted_or_read_only(small, tmp_path, capfd, monkeypatch, err):
    """The same refusal where the file system says no (simulated: the tests may run as root)."""
    import tempfile

    def refuse(*a, **k):
        raise OSError(err, os.strerror(err))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    out = tmp_path / "out"
    assert_clean_error(run(small, out), capfd, out, f"--out {out}", os.strerror(err))
    assert not out.exists()


def test_reused_out_keeps_no_file_of_the_previous_run(small, tmp_path):
    out = tmp_path / "out"
    (out / "keyframes").mkdir(parents=True)
    (out / "keyframes" / "99_idepth.npy").write_bytes(b"a keyframe of an earlier, longer run")
    (out / "scan_heatmap.png").write_bytes(b"of a mapping run")
    (out / "notes.txt").write_text("the user's own file\n")
    assert run(small, out, "--depth-source", "dataset") == 0
    names = output_names(out)
    assert "keyframes" not in names and "scan_heatmap.png" not in names  # not this mode's
    assert "notes.txt" in names                                         # not an output name


def test_stale_staging_folder_of_a_killed_run_is_removed(small, tmp_path):
    out = tmp_path / "out"
    dead = out / ".lsdflow-outputs.999999999.abc.tmp"   # no such process
    (dead / "keyframes").mkdir(parents=True)
    (dead / "trajectory.txt").write_text("half\n")
    live = out / f".lsdflow-outputs.{os.getpid()}.x.tmp"   # a live writer's: kept
    live.mkdir()
    assert remove_stale_stages(out) == [dead]
    live.rmdir()
    dead.mkdir()
    assert run(small, out, "--depth-source", "dataset") == 0
    assert not [n for n in output_names(out) if n.startswith(".")]


def test_output_files_honour_the_umask(small, tmp_path):
    out = tmp_path / "out"
    old = os.umask(0o027)
    try:
        assert run(small, out, "--depth-source", "dataset") == 0
    finally:
        os.umask(old)
    for p in out.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o640, p


# ------------------------------------------------------------------------- parameters, tuning ----
@pytest.mark.parametrize("option,item", [("--param", "TRACK_CU=--1"), ("--param", "TRACK_UNROLL=²"),
                                         ("--map-param", "MAP_CU=--2"), ("--param", "TRACK_CU=1.5")])
def test_malformed_parameter_value(small, tmp_path, capfd, option, item):
    out = tmp_path / "out"
    name, value = item.split("=")
    assert_clean_error(run(small, out, option, item), capfd, out, option, name, repr(value))


def _tuning(tmp_path, data: bytes) -> Path:
    p = tmp_path / "tuning.json"
    p.write_bytes(data)
    return p


GOOD_TUNING = json.dumps({"format": "lsdflow-tuning", "version": 1, "pipeline": "tracking",
                          "params": {"TRACK_CU": 1}})


@pytest.mark.parametrize("case,data,needle", [
    ("utf16", GOOD_TUNING.encode("utf-16"), "UTF-16"),
    ("latin1", GOOD_TUNING.replace("}}", "}, \"note\": \"caf\u00e9\"}").encode("latin-1"),
     "not UTF-8"),
    ("nested", b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
])
def test_tuning_file_that_cannot_be_parsed(small, tmp_path, capfd, case, data, needle):
    out = tmp_path / "out"
    p = _tuning(tmp_path, data)
    assert_clean_error(run(small, out, "--tuning", str(p)), capfd, out, str(p), needle)


def test_tuning_file_that_cannot_be_read(small, tmp_path, capfd, monkeypatch):
    p = _tuning(tmp_path, GOOD_TUNING.encode())
    real = Path.read_bytes

    def denied(self):
        if self == p:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", denied)
    out = tmp_path / "out"
    assert_clean_error(run(small, out, "--tuning", str(p)), capfd, out, str(p), "Permission denied")


# ------------------------------------------------------------------------------ ground truth ----
def _zero_quaternion(seq: Path) -> int:
    lines = (seq / "groundtruth.txt").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#"))
    parts = lines[k].split()
    lines[k] = " ".join(parts[:4] + ["0", "0", "0", "0"])
    (seq / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    return k + 1


@pytest.mark.parametrize("extra", [(), ("--pose-source", "groundtruth"), ("--depth-source", "dataset")])
def test_groundtruth_with_a_zero_length_quaternion(small, tmp_path, capfd, extra):
    seq, out = copy_seq(small, tmp_path / "s"), tmp_path / "out"
    line = _zero_quaternion(seq)
    assert_clean_error(run(seq, out, *extra), capfd, out, str(seq / "groundtruth.txt"),
                       f"line {line}", "zero length")


def test_json_outputs_never_hold_bare_nan(tmp_path):
    data = {"a": float("nan"), "b": [1.0, float("inf"), np.float32("nan")], "c": np.array([np.nan, 2.0]),
            "d": {"e": -np.inf, "f": 3}}
    text = dumps(data)
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": [None, 2.0],
                                "d": {"e": None, "f": 3}}
    write_json(tmp_path / "x.json", data)
    json.loads((tmp_path / "x.json").read_text(), parse_constant=lambda c: pytest.fail(c))


# ------------------------------------------------------------------------------------ images ----
def test_eight_bit_depth_png_is_refused(small, tmp_path, capfd):
    seq, out = copy_seq(small, tmp_path / "s"), tmp_path / "out"
    first = sorted((seq / "depth").glob("*.png"))[0]
    d = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(first), (d // 256).astype(np.uint8))
    assert_clean_error(run(seq, out, "--depth-source", "dataset"), capfd, out, str(first),
                       "16-bit")


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_corrupt_png_gives_one_line_and_no_decoder_noise(small, tmp_path, capfd, damage):
    seq, out = copy_seq(small, tmp_path / "s"), tmp_path / "out"
    last = sorted((seq / "rgb").glob("*.png"))[-1]
    data = bytearray(last.read_bytes())
    if damage == "truncate":
        data = data[:len(data) // 2]
    else:
        data[len(data) // 2] ^= 0xFF   # inside the image data: a bad checksum
    last.write_bytes(bytes(data))
    line = assert_clean_error(run(seq, out, "--depth-source", "dataset"), capfd, out, str(last),
                              "missing or unreadable")
    assert "libpng" not in line


def test_saturated_frames_are_lost_not_tracked(tum_xyz, tmp_path):
    """Three white (saturated) frames in fr1/xyz: no gradient, so no track. Before the fix the
    first was tracked as not lost (the initialisation phase counts only divergence), with a
    false jump. The normal frames before them are tracked as before."""
    seq, out = copy_seq(tum_xyz, tmp_path / "s"), tmp_path / "out"
    rgb = [ln.split()[1] for ln in (seq / "rgb.txt").read_text().splitlines()
           if ln.strip() and not ln.startswith("#")]
    for name in rgb[6:9]:
        cv2.imwrite(str(seq / name), np.full((480, 640, 3), 255, np.uint8))
    assert run(seq, out, "--camera", "tum1", "--depth-source", "dataset", "--max-frames", "9") == 0
    frames = json.loads((out / "stats.json").read_text())["frames"]
    assert [f["lost"] for f in frames] == [False] * 6 + [True] * 3


# ------------------------------------------------------------------------------------- bench ----
def test_bench_frames_0(small, capfd):
    assert_clean_error(main(["bench", "--what", "tracking", str(small), "--frames", "0"]), capfd,
                       None, "--frames", "at least 1")


@pytest.mark.parametrize("what,needle", [("mapping", "no keyframe update"),
                                         ("tracking", "no tracked frame")])
def test_bench_on_a_one_frame_sequence(small, tmp_path, capfd, what, needle):
    seq = copy_seq(small, tmp_path / "s")
    lines = (seq / "rgb.txt").read_text().splitlines()
    data = [ln for ln in lines if ln.strip() and not ln.startswith("#")]
    (seq / "rgb.txt").write_text("\n".join(data[:1]) + "\n")
    assert_clean_error(main(["bench", "--what", what, str(seq), "--frames", "3",
                             "--repeats", "1", "--json"]), capfd, None, str(seq), needle)


def test_bench_compare_kernel_tree_that_does_not_build(small, tmp_path, capfd):
    from lsdflow.resources import kernel_dir

    tree = tmp_path / "kernels"
    shutil.copytree(kernel_dir(), tree)
    broken = tree / "mapping" / "common.h"
    broken.write_text(broken.read_text() + "\nthis is not C;\n")
    rc = main(["bench", "--what", "mapping", str(small), "--frames", "2", "--repeats", "1",
               "--reference-frames", "0", "--compare", "base=", "--compare", f"broken=@{tree}"])
    assert_clean_error(rc, capfd, None, f"kernel tree {tree}", str(broken), "error:")


def test_a_terminated_write_leaves_no_staging_folder(tmp_path):
    """SIGTERM while the outputs are staged: the staging folder goes, and so does the --out that
    the write created."""
    import signal

    from lsdflow.io import staged_outputs

    out = tmp_path / "out"
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit):
        with staged_outputs(out) as stage:
            (stage / "trajectory.txt").write_text("half\n")
            os.kill(os.getpid(), signal.SIGTERM)
    assert not out.exists()
    assert signal.getsignal(signal.SIGTERM) is before  # the previous handler is back


# ------------------------------------------------------------------------------------- video ----
@pytest.mark.parametrize("case", ["mp4-truncated", "avi-truncated", "mp4-corrupt", "not-a-video"])
def test_damaged_video_gives_one_line_and_no_decoder_noise(tmp_path, capfd, case):
    """FFmpeg's own lines (``[mov,mp4,... @ 0x...] moov atom not found``, ``[mjpeg @ ...]
    overread 8``) used to come before the error line, or instead of one."""
    from reader_data import write_video

    kind, damage = case.split("-", 1)
    good = write_video(tmp_path / "v" / f"clip.{'avi' if kind == 'avi' else 'mp4'}",
                       fourcc="MJPG" if kind == "avi" else "mp4v")
    data = bytearray(good.read_bytes())
    if damage == "truncated":
        data = data[: len(data) * 2 // 3]
    elif damage == "corrupt":
        for i in range(len(data) * 6 // 10, len(data) * 6 // 10 + 200, 3):
            data[i] ^= 0x5A
    else:
        data = bytearray(b"this is a text file, not a video\n")
    bad = good.with_name(f"bad{good.suffix}")
    bad.write_bytes(bytes(data))
    out = tmp_path / "out"
    line = assert_clean_error(run(bad, out), capfd, out, f"video {bad}")
    assert "cannot be opened" in line or "is damaged or truncated at frame" in line
    assert not out.exists()


# ------------------------------------------------------------------- lsdflow synth, argparse ----
SYNTH_BAD = [("--frames", v) for v in ("0", "-3", "2.5", "x", "100001")] + \
    [("--seed", v) for v in ("-1", "x", "1.5")] + \
    [("--noise", v) for v in ("-1", "nan", "inf", "x", "256")] + \
    [("--size", v) for v in ("0x0", "100x128", "160x8192", "160", "160x128x3", "x", "-16x32")] + \
    [("--exposure-jitter", v) for v in ("-0.1", "nan", "inf", "x", "1.5")] + \
    [("--blur", v) for v in ("0", "-1", "1.5", "x", "65")] + \
    [("--motion", "spin")]


@pytest.mark.parametrize("flag,value", SYNTH_BAD, ids=[f"{f}={v}" for f, v in SYNTH_BAD])
def test_synth_bad_value_names_the_flag(tmp_path, capfd, monkeypatch, flag, value):
    monkeypatch.chdir(tmp_path)
    rc = main(["synth", "seq", "--frames", "1", "--size", "32x32", flag, value])
    assert_clean_error(rc, capfd, None, flag)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv,needle", [
    (["synth", "seq", "--blur"], "--blur"),
    (["synth"], "outdir"),
    (["run", "seq", "--out", "o", "--max-frames", "x"], "--max-frames"),
    (["run", "seq"], "--out"),
    (["bench", "--what", "tracking", "--repeats", "0"], "--repeats"),
    (["bench", "--what", "everything"], "--what"),
    (["eval", "seq", "--out", "o", "--bogus"], "unrecognized arguments: --bogus"),
    (["tune", "--budget", "x"], "--budget"),
    (["model", "--clock", "x"], "--clock"),
    (["nonsense"], "nonsense"),
    ([], "COMMAND"),
])
def test_argparse_errors_are_one_line(tmp_path, capfd, monkeypatch, argv, needle):
    """argparse printed its usage text before its error line; now one line like every error."""
    monkeypatch.chdir(tmp_path)
    assert_clean_error(main(argv), capfd, None, needle, "--help")
    assert os.listdir(tmp_path) == []


def test_help_and_version_still_exit_0(capfd):
    for argv in (["--help"], ["synth", "--help"], ["--version"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    assert "usage: lsdflow" in capfd.readouterr().out


# ------------------------------------------------ bench, tune, eval: values of the wrong range ----
@pytest.mark.parametrize("argv,needle", [
    (["bench", "--what", "tracking", "{seq}", "--reference-frames", "-1"], "--reference-frames"),
    (["tune", "tracking", "{seq}", "--repeats", "0"], "--repeats"),
    (["tune", "tracking", "{seq}", "--frames", "0"], "--frames"),
    (["tune", "mapping", "{seq}", "--check-items", "0"], "--check-items"),
    (["tune", "tracking", "{seq}", "--seed", "-1"], "--seed"),
    (["tune", "tracking", "{seq}", "--time-limit", "-5"], "--time-limit"),
    (["tune", "tracking", "{seq}", "--time-limit", "nan"], "--time-limit"),
    (["eval", "{seq}", "--out", "{out}", "--max-frames", "0"], "--max-frames"),
    (["eval", "{seq}", "--out", "{out}", "--fps", "-2"], "--fps"),
    (["eval", "{seq}", "--out", "{out}", "--ray", "no-port-here"], "expected HOST:PORT"),
    (["eval", "{seq}", "--out", "{out}", "--ray", "127.0.0.1:1"], "cannot connect"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_bench_tune_eval_refuse_a_value_out_of_range(small, tmp_path, capfd, argv, needle):
    """Each used to run (clamped or ignored), hang (an unreachable Ray address: Ray retries for
    minutes), or trace back; now refused before any work, nothing written."""
    out = tmp_path / "out"
    argv = [a.format(seq=small, out=out) for a in argv]
    if argv[0] == "tune":
        argv += ["--out", str(tmp_path / "sweep.json"), "--no-tuning-file"]
    assert_clean_error(main(argv), capfd, out, needle)
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------ sequence files, from run ----
def _edit(path: Path, edit) -> None:
    path.write_text(edit(path.read_text()))


@pytest.mark.parametrize("case,edit,needle", [
    ("camera-nan", lambda d: _edit(d / "camera.txt", lambda t: "nan" + t[t.index(" "):]),
     "camera.txt line 1: field fx/w is not finite: 'nan'"),
    ("rgb-not-increasing", lambda d: _edit(d / "rgb.txt", lambda t: "\n".join(
        (lambda ls, i: ls[:i[0]] + [ls[i[1]], ls[i[0]]] + ls[i[1] + 1:])(
            t.splitlines(), [k for k, ln in enumerate(t.splitlines()) if not ln.startswith("#")][:2]))
        + "\n"), "timestamps must increase, but 1000000000.0 follows 1000000000.033333"),
])
def test_broken_sequence_file_from_run(small, tmp_path, capfd, case, edit, needle):
    seq, out = copy_seq(small, tmp_path / "s"), tmp_path / "out"
    edit(seq)
    line = assert_clean_error(run(seq, out), capfd, out, needle)
    assert "np.float64" not in line


def test_reader_layout_errors_from_run(tmp_path, capfd):
    """A EuRoC sensor.yaml without a key, a KITTI calib.txt without P0, a times.txt that goes
    back: one line each from the command line (the readers' own tests check the messages)."""
    from reader_data import write_euroc, write_folder, write_kitti

    euroc = write_euroc(tmp_path / "euroc")
    euroc = euroc[0] if isinstance(euroc, tuple) else euroc
    yaml = next(euroc.rglob("sensor.yaml"))
    _edit(yaml, lambda t: "\n".join(ln for ln in t.splitlines() if not ln.startswith("intrinsics")))
    kitti = write_kitti(tmp_path / "kitti")
    kitti = kitti[0] if isinstance(kitti, tuple) else kitti
    calib = next(kitti.rglob("calib.txt"))
    _edit(calib, lambda t: "\n".join(ln for ln in t.splitlines() if not ln.startswith("P0")))
    folder = write_folder(tmp_path / "folder", times=True)
    _edit(folder / "times.txt", lambda t: "\n".join(t.splitlines()[::-1]))
    for seq, needle in [(euroc, "field 'intrinsics' is missing"), (calib.parent, "no line 'P0: ...'"),
                        (folder, "times.txt line 2: timestamps must increase")]:
        out = tmp_path / "out"
        assert_clean_error(run(seq, out), capfd, out, needle)


@pytest.mark.parametrize("frames", ["0", "-5", "100001"])
def test_demo_frames_out_of_range_is_refused_before_rendering(tmp_path, capfd, frames):
    """The demo printed 'rendering 0 synthetic frames ...' before synth's error."""
    out = tmp_path / "demo"
    assert_clean_error(main(["demo", "--out", str(out), "--frames", frames]), capfd, None,
                       "--frames must be an integer from 1 to 100000")
    assert not out.exists()


# ----------------------------------------------------- stderr capture against other writers ----
def test_progress_line_during_a_decode_does_not_make_a_good_image_unreadable(tmp_path, capfd,
                                                                             monkeypatch):
    """On a terminal, `lsdflow run` on fr1/xyz stopped at frame 3 with 'image ... is missing or
    unreadable': the progress bar, redrawn by the tracking thread, was written while the reader
    thread had fd 2 captured around a PNG decode, and was taken for libpng's complaint. The
    decode here lets another thread write a progress line while it runs; that line must wait
    for the capture to end (imageio.STDERR_LOCK), not land inside it."""
    import threading

    from lsdflow import imageio
    from lsdflow.progress import Progress

    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.full((16, 16), 128, np.uint8))
    real = cv2.imdecode
    fd2 = open(2, "w", closefd=False)  # like sys.stderr outside pytest: file descriptor 2
    writer = threading.Thread(target=lambda: Progress(1, "slam", stream=fd2).update(1))

    def decode_while_another_thread_writes(buf, flags):
        writer.start()
        writer.join(timeout=0.5)  # blocked on the lock: the line comes after the capture
        return real(buf, flags)

    monkeypatch.setattr(imageio.cv2, "imdecode", decode_while_another_thread_writes)
    img = imageio.read_image(good)
    writer.join()
    assert img is not None and int(img[0, 0]) == 128
    assert "slam: 1/1" in capfd.readouterr().err  # written, once the capture was over


def test_bench_error_exits_2_from_a_fresh_process(small, tmp_path):
    """bench --what tracking built its systems and never closed them: with the back end's
    thread still in a constraint search at exit, the interpreter's shutdown aborted the process
    ('terminate called without an active exception', exit 134) after the error line (5 runs in
    6 before the fix). The exit status only shows from a process of its own."""
    import subprocess
    import sys

    seq = copy_seq(small, tmp_path / "s")
    rows = [ln for ln in (seq / "rgb.txt").read_text().splitlines()
            if ln.strip() and not ln.startswith("#")]
    (seq / "rgb.txt").write_text(rows[0] + "\n")
    proc = subprocess.run([sys.executable, "-m", "lsdflow", "bench", "--what", "tracking", str(seq),
                           "--frames", "3", "--json"], capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "no tracked frame" in lines[0], proc.stderr


def test_a_failed_run_leaves_no_worker_thread_running(small, tmp_path, capfd):
    """After a run stops on a bad frame, no thread it started (back end, relocaliser, mapping)
    is still alive: one left inside a Sim(3) search (OpenCL) when the interpreter shut down
    aborted the process after the error line (exit 134 or 139 instead of 2; fr1/xyz with a
    corrupt PNG at frame 30: 3 runs in 3, later 1 in 3 under load). threads.stop_workers."""
    import threading

    seq, out = copy_seq(small, tmp_path / "s"), tmp_path / "out"
    last = sorted((seq / "rgb").glob("*.png"))[-1]
    last.write_bytes(last.read_bytes()[:100])
    before = set(threading.enumerate())
    assert_clean_error(run(seq, out), capfd, out, str(last))
    left = [t.name for t in set(threading.enumerate()) - before if t.is_alive()]
    assert left == [], f"threads still running: {left}"
