"""Tests of the ``lsdflow`` command line (host/cli.py), called in-process through ``main``.

Bad input: every user error returns exit status 2 and prints exactly one line
``lsdflow: error: ...`` naming the file, line, field, parameter or device concerned, no traceback,
and leaves nothing in the ``--out`` folder (it does not exist afterwards, or is still empty /
holds only what was there before). Output is captured at the file-descriptor level (``capfd``),
so warnings printed by native libraries (OpenCV, PoCL) would count as extra lines too.

Good input: ``synth``, ``devices``, ``params``, ``python -m lsdflow --help``, ``run`` on a rendered
640x480 sequence (with an ATE bound) and ``bench --json``.

Sequences are rendered once per session with lsdflow.synth: 3 frames at 160x128 (the base of the
broken folders) and 12 frames at 640x480 (the synthetic textures are sized for 640x480).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow import plots
from lsdflow.camera import Camera, write_calibration
from lsdflow.cli import main
from lsdflow.datasets import open_sequence
from lsdflow.synth import render_sequence

REPO_ROOT = Path(__file__).resolve().parent.parent

#: ATE bound of the 12-frame synthetic run: measured 0.66 mm RMSE (max 1.4 mm) over 12 frames
#: with 2 keyframes; the depth and poses are exact, so what remains is 8-bit rounding and
#: anti-aliasing of the renders and tracking at 320x240 (level 1). 1.5 mm is about twice the
#: measured value; a sign or frame-convention error costs centimetres.
SYNTH_ATE_RMSE_BOUND_M = 0.0015

BENCH_KEYS = ("track_ms_median", "track_ms_p95", "track_ms_p99", "reference_ms_median",
              "keypoints_median", "device")


# ---------------------------------------------------------------------------------- fixtures ----
@pytest.fixture(scope="session")
def small_seq(tmp_path_factory) -> Path:
    """3 rendered frames at 160x128 (TUM layout with depth, ground truth and camera.txt)."""
    return render_sequence(tmp_path_factory.mktemp("cli") / "small", frames=3, width=160, height=128)


@pytest.fixture(scope="session")
def synth_seq(tmp_path_factory) -> Path:
    """12 rendered frames at 640x480, xyz motion."""
    return render_sequence(tmp_path_factory.mktemp("cli") / "synth12", frames=12, motion="xyz")


def copy_seq(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def assert_clean_error(rc: int, capfd, out_dir: Path | None, *needles: str,
                       before: set[str] = frozenset()) -> str:
    """Exit 2, one ``lsdflow: error:`` line containing every needle, no traceback, no outputs."""
    captured = capfd.readouterr()
    assert rc == 2, f"exit status {rc}, stderr: {captured.err!r}"
    assert "Traceback" not in captured.err + captured.out
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one error line, got {lines!r}"
    line = lines[0]
    assert line.startswith("lsdflow: error: "), line
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    if out_dir is not None:
        left = set(os.listdir(out_dir)) if out_dir.exists() else set()
        assert left == set(before), f"--out holds {sorted(left - set(before))}"
    return line


def run(seq: Path, out: Path, *extra: str) -> int:
    return main(["run", str(seq), "--out", str(out), "--quiet", *extra])


# ---------------------------------------------------------------------------- bad sequences ----
def test_missing_sequence_folder(tmp_path, capfd):
    seq, out = tmp_path / "nowhere", tmp_path / "out"
    assert_clean_error(run(seq, out), capfd, out, str(seq), "does not exist")


def test_folder_without_rgb_txt(tmp_path, capfd):
    seq, out = tmp_path / "empty", tmp_path / "out"
    seq.mkdir()
    (seq / "notes.txt").write_text("not a sequence\n")
    assert_clean_error(run(seq, out), capfd, out, str(seq), "rgb.txt")


def test_malformed_rgb_txt_line(small_seq, tmp_path, capfd):
    seq, out = copy_seq(small_seq, tmp_path / "s"), tmp_path / "out"
    text = (seq / "rgb.txt").read_text().splitlines()
    text.insert(4, "1000000000.050000")  # a line with the file name missing: line 5
    (seq / "rgb.txt").write_text("\n".join(text) + "\n")
    assert_clean_error(run(seq, out), capfd, out, str(seq / "rgb.txt"), "line 5",
                       "timestamp filename")


def test_non_numeric_timestamp_in_rgb_txt(small_seq, tmp_path, capfd):
    seq, out = copy_seq(small_seq, tmp_path / "s"), tmp_path / "out"
    text = (seq / "rgb.txt").read_text().replace("1000000000.000000 rgb", "l000000000.000000 rgb", 1)
    (seq / "rgb.txt").write_text(text)
    assert_clean_error(run(seq, out), capfd, out, "rgb.txt line 4", "'l000000000.000000'")


def test_rgb_txt_naming_a_missing_first_image(small_seq, tmp_path, capfd):
    seq, out = copy_seq(small_seq, tmp_path / "s"), tmp_path / "out"
    first = sorted((seq / "rgb").iterdir())[0]
    first.unlink()
    assert_clean_error(run(seq, out), capfd, out, str(first), "missing or unreadable")


def test_rgb_txt_naming_a_missing_later_image_fails_mid_run_without_outputs(small_seq, tmp_path,
                                                                            capfd):
    """The reader validates the first image eagerly and reads the others lazily: frame 2 fails
    after two frames were tracked, and still no output file exists."""
    seq, out = copy_seq(small_seq, tmp_path / "s"), tmp_path / "out"
    last = sorted((seq / "rgb").iterdir())[-1]
    last.unlink()
    assert_clean_error(run(seq, out), capfd, out, str(last), "rgb.txt entry 3",
                       "missing or unreadable")


def test_image_size_differing_from_the_calibration(small_seq, tmp_path, capfd):
    seq, out = copy_seq(small_seq, tmp_path / "s"), tmp_path / "out"
    write_calibration(seq / "camera.txt", Camera(320, 256, 260.0, 260.0, 159.5, 127.5))
    assert_clean_error(run(seq, out), capfd, out, "image size 160x128", "320x256",
                       str(seq / "camera.txt"))


def test_image_size_the_pyramid_cannot_divide_is_cropped(tmp_path):
    """100x100 is cropped to the central 96x96 at undistortion (issue 10), the camera moved."""
    seq, out = tmp_path / "s100", tmp_path / "out"
    (seq / "rgb").mkdir(parents=True)
    image = np.random.default_rng(0).integers(0, 256, (100, 100), dtype=np.uint8)
    cv2.imwrite(str(seq / "rgb" / "1.000000.png"), image)
    (seq / "rgb.txt").write_text("# timestamp filename\n1.000000 rgb/1.000000.png\n")
    write_calibration(seq / "camera.txt", Camera(100, 100, 90.0, 90.0, 49.5, 49.5))
    assert run(seq, out, "--depth-source", "mapping") == 0
    cam = json.loads((out / "stats.json").read_text())["run"]["camera"]
    assert (cam["width"], cam["height"], cam["cx"], cam["cy"]) == (96, 96, 47.5, 47.5)


def test_camera_preset_of_another_size(small_seq, tmp_path, capfd):
    out = tmp_path / "out"
    assert_clean_error(run(small_seq, out, "--camera", "tum1"), capfd, out, "160x128", "640x480",
                       "preset tum1")


def test_malformed_groundtruth_line_fails_before_any_output(small_seq, tmp_path, capfd):
    seq, out = copy_seq(small_seq, tmp_path / "s"), tmp_path / "out"
    with open(seq / "groundtruth.txt", "a") as f:
        f.write("1000000000.100000 0 0 zero 0 0 0 1\n")
    assert_clean_error(run(seq, out), capfd, out, str(seq / "groundtruth.txt"), "line 7",
                       "field tz is not a number")


# ------------------------------------------------------------------ bad options / settings ----
def test_unknown_device(small_seq, tmp_path, capfd):
    out = tmp_path / "out"
    line = assert_clean_error(run(small_seq, out, "--device", "no-such-device"), capfd, out,
                              "unknown OpenCL device 'no-such-device'", "available devices")
    assert "[0:0]" in line  # the listing is kept, on the same line


@pytest.mark.parametrize("param, needles", [
    ("NOPE=1", ("--param", "unknown tracking parameter 'NOPE'")),
    ("TRACK_CU=99", ("--param", "TRACK_CU = '99' is not allowed", "allowed values")),
    ("TRACK_UNROLL=abc", ("TRACK_UNROLL = 'abc' is not allowed",)),
    ("TRACK_CU", ("--param expects NAME=VALUE", "'TRACK_CU'")),
])
def test_invalid_param(small_seq, tmp_path, capfd, param, needles):
    out = tmp_path / "out"
    assert_clean_error(run(small_seq, out, "--param", param), capfd, out, *needles)


def test_params_breaking_a_cross_rule(small_seq, tmp_path, capfd):
    out = tmp_path / "out"
    rc = run(small_seq, out, "--param", "TRACK_UNROLL=16", "--param", "TRACK_BANKS=4")
    assert_clean_error(rc, capfd, out, "TRACK_BANKS (4) must be a multiple of TRACK_UNROLL (16)")


@pytest.mark.parametrize("content, needles", [
    ('{"format": "lsdflow-tuning", "version": 1,', ("not valid JSON", "line 1")),
    ('[1, 2]', ("expected a JSON object",)),
    ('{"format": "other", "version": 1, "pipeline": "tracking", "params": {}}', ("field 'format'",)),
    ('{"format": "lsdflow-tuning", "version": 1, "pipeline": "tracking", "params": '
     '{"TRACK_UNROLL": 3}}', ("TRACK_UNROLL = 3 is not allowed",)),
    ('{"format": "lsdflow-tuning", "version": 1, "pipeline": "tracking", "params": '
     '{"TRACK_WIDTH": 3}}', ("unknown tracking parameter 'TRACK_WIDTH'",)),
])
def test_malformed_tuning_file(small_seq, tmp_path, capfd, content, needles):
    tuning, out = tmp_path / "tuning.json", tmp_path / "out"
    tuning.write_text(content)
    assert_clean_error(run(small_seq, out, "--tuning", str(tuning)), capfd, out, str(tuning), *needles)


def test_missing_tuning_file(small_seq, tmp_path, capfd):
    tuning, out = tmp_path / "absent.json", tmp_path / "out"
    assert_clean_error(run(small_seq, out, "--tuning", str(tuning)), capfd, out, str(tuning),
                       "does not exist")


def test_out_that_is_a_file(small_seq, tmp_path, capfd):
    out = tmp_path / "out.txt"
    out.write_text("keep me\n")
    assert_clean_error(run(small_seq, out), capfd, None, str(out), "not a folder")
    assert out.read_text() == "keep me\n"


def test_existing_empty_out_stays_empty_on_error(small_seq, tmp_path, capfd):
    out = tmp_path / "out"
    out.mkdir()
    assert_clean_error(run(small_seq, out, "--device", "no-such-device"), capfd, out, "no-such-device")
    assert out.is_dir()


# ------------------------------------------------------------- failures while writing ----
def test_failure_while_writing_outputs_leaves_no_files(small_seq, tmp_path, monkeypatch):
    """A crash after some outputs were produced (here: in the trajectory plot, after
    trajectory.txt and tracking_ms.png) removes them all again, and the --out it created."""
    def broken_plot(*args, **kwargs):
        raise RuntimeError("plot failed")

    monkeypatch.setattr(plots, "plot_trajectories", broken_plot)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="plot failed"):
        run(small_seq, out)
    assert not out.exists()


def test_failure_while_writing_keeps_an_existing_out_untouched(small_seq, tmp_path, monkeypatch):
    def broken_plot(*args, **kwargs):
        raise RuntimeError("plot failed")

    monkeypatch.setattr(plots, "plot_trajectories", broken_plot)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("unrelated\n")
    with pytest.raises(RuntimeError, match="plot failed"):
        run(small_seq, out)
    assert os.listdir(out) == ["mine.txt"]


# ---------------------------------------------------------------------------- good input ----
def test_synth_writes_the_tum_layout(tmp_path, capfd):
    out = tmp_path / "syn"
    assert main(["synth", str(out), "--frames", "3", "--size", "160x128"]) == 0
    captured = capfd.readouterr()
    assert captured.out.strip() == str(out)
    assert sorted(p.name for p in out.iterdir()) == [
        "README.md", "camera.txt", "depth", "depth.txt", "groundtruth.txt", "rgb", "rgb.txt"]
    assert len(list((out / "rgb").glob("*.png"))) == 3
    assert len(list((out / "depth").glob("*.png"))) == 3
    seq = open_sequence(out)
    assert len(seq) == 3 and seq.camera.size == (160, 128) and seq.has_groundtruth
    assert seq[2].depth is not None and seq[2].image.shape == (128, 160)


def test_synth_with_a_size_the_pyramid_cannot_divide(tmp_path, capfd):
    out = tmp_path / "syn"
    rc = main(["synth", str(out), "--frames", "3", "--size", "100x100"])
    assert_clean_error(rc, capfd, out, "--size width must be a multiple of 16")


def test_devices_lists_at_least_one_device(capfd):
    assert main(["devices"]) == 0
    lines = capfd.readouterr().out.splitlines()
    assert lines and all(ln.startswith("[") and "] " in ln for ln in lines), lines
    assert lines[0].startswith("[0:0] ")


def test_params_prints_the_table(capfd):
    assert main(["params"]) == 0
    out = capfd.readouterr().out
    assert out.splitlines()[0].startswith("| parameter | default | allowed | meaning |")
    for name in ("TRACK_BANKS", "TRACK_UNROLL", "TRACK_FIXED_POINT", "TRACK_CU", "TRACK_VARIANT"):
        assert f"`{name}`" in out


def test_python_m_lsdflow_help(tmp_path):
    # from a folder outside the checkout: the installed package, not the repository's host/
    proc = subprocess.run([sys.executable, "-m", "lsdflow", "--help"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: lsdflow")
    for command in ("run", "demo", "synth", "bench", "devices", "params"):
        assert command in proc.stdout


def test_run_on_a_synthetic_sequence_writes_all_outputs_with_small_ate(synth_seq, tmp_path):
    out = tmp_path / "out"
    assert run(synth_seq, out, "--depth-source", "dataset") == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "eval.json", "graph.txt", "map.ply", "stats.json", "tracking_ms.png", "trajectory.png",
        "trajectory.txt"]
    lines = [ln for ln in (out / "trajectory.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == 12 and all(len(ln.split()) == 8 for ln in lines)
    stats = json.loads((out / "stats.json").read_text())
    assert stats["summary"]["frames"] == 12 and stats["summary"]["lost_frames"] == 0
    ev = json.loads((out / "eval.json").read_text())["trajectory"]  # the one layout of every mode
    assert ev["n_gt_matched"] == 12
    assert ev["ate_rmse"] < SYNTH_ATE_RMSE_BOUND_M, f"ATE RMSE {ev['ate_rmse'] * 1e3:.2f} mm"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging leftovers


def test_bench_json_prints_one_object_with_the_timing_keys(synth_seq, capfd):
    rc = main(["bench", "--what", "tracking", str(synth_seq), "--frames", "3",
               "--reference-frames", "1", "--json"])
    assert rc == 0
    out = capfd.readouterr().out.strip()
    assert len(out.splitlines()) == 1
    result = json.loads(out)
    assert isinstance(result, dict)
    for key in BENCH_KEYS:
        assert key in result, key
    assert result["frames"] == 3 and result["reference_frames"] == 1
    assert result["keypoints_median"] > 1000 and isinstance(result["device"], str)


def test_params_prints_the_sim3_table(capfd):
    assert main(["params", "--what", "sim3"]) == 0
    out = capfd.readouterr().out
    for name in ("SIM3_BANKS", "SIM3_UNROLL", "SIM3_CU", "SIM3_VARIANT"):
        assert f"`{name}`" in out
    assert "TRACK_BANKS" not in out


def test_model_predicts_from_a_runs_stats(small_seq, tmp_path, capfd):
    out = tmp_path / "out"
    assert run(small_seq, out) == 0
    capfd.readouterr()
    assert main(["model", str(out / "stats.json"), "--json"]) == 0
    got = json.loads(capfd.readouterr().out)
    assert "tracking" in got and "mapping" in got


def test_groundtruth_flag_replaces_the_sequences_own(small_seq, tmp_path, capfd):
    """--groundtruth FILE reaches the reader: a file whose every pose is missing for the run's
    stamps is refused by --pose-source groundtruth, naming that file."""
    seq = copy_seq(small_seq, tmp_path / "s")
    gt = tmp_path / "other_gt.txt"
    gt.write_text("5000000000.0 0 0 0 0 0 0 1\n5000000001.0 0 0 0 0 0 0 1\n")
    out = tmp_path / "out"
    rc = run(seq, out, "--pose-source", "groundtruth", "--groundtruth", str(gt))
    assert_clean_error(rc, capfd, out, "other_gt.txt")


def test_bench_passes_the_sequence_options_on(small_seq, tmp_path, capfd):
    """bench takes --groundtruth like run: a file whose poses miss every frame is refused by the
    mapping bench (ground-truth poses), naming that file."""
    gt = tmp_path / "other_gt.txt"
    gt.write_text("5000000000.0 0 0 0 0 0 0 1\n5000000001.0 0 0 0 0 0 0 1\n")
    rc = main(["bench", "--what", "mapping", str(small_seq), "--frames", "2", "--repeats", "1",
               "--reference-frames", "0", "--groundtruth", str(gt)])
    assert_clean_error(rc, capfd, None, "other_gt.txt")


def test_closed_stdout_pipe_stops_quietly():
    """``lsdflow params | head -0``: the reader is gone before the first write; the command stops
    with the shell's SIGPIPE status and no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "lsdflow", "params"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()             # before the interpreter has even imported lsdflow
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == ""
