"""The mapping side of the ``lsdflow`` command line (host/cli.py), called in-process via ``main``.

* ``run SEQ --pose-source groundtruth``: keyframes.txt, keyframes/<id>_idepth.npy / _var.npy /
  _idepth.png, eval.json (depth section), stats.json (per-update statistics), scan_heatmap.png;
* ``run SEQ`` (monocular, the default): trajectory.txt (one line per frame) and eval.json with a
  Sim(3)-aligned trajectory section next to the depth section;
* clean errors (exit 2, one ``lsdflow: error:`` line, no traceback, no outputs): ground-truth
  poses with dataset depth, ground-truth poses without groundtruth.txt, bad ``--map-param``;
* ``bench --what mapping --json`` (one JSON object; no assertion on timings) and
  ``params --what mapping``.

One sequence of 10 frames at 640x480 (the synthetic textures are sized for it) is rendered once
for the module; each mode runs once (module fixtures) and several tests read its outputs.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.cli import main
from lsdflow.mapping import codes
from lsdflow.mapping.params import MAPPING_PARAMS
from lsdflow.synth import render_sequence

from test_cli import assert_clean_error  # tests/ is on sys.path (pytest rootdir import mode)

FRAMES = 10
W, H = 640, 480
BENCH_KEYS = ("map_ms_median", "map_ms_p95", "map_ms_p99", "reference_ms_median",
              "scan_steps_median", "device")


def run(seq: Path, out: Path, *extra: str) -> int:
    return main(["run", str(seq), "--out", str(out), "--quiet", *extra])


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    return render_sequence(tmp_path_factory.mktemp("climap") / "xyz10", frames=FRAMES, motion="xyz")


@pytest.fixture(scope="module")
def gt_out(seq, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("climap") / "gt"
    assert run(seq, out, "--pose-source", "groundtruth") == 0
    return out


@pytest.fixture(scope="module")
def mono_out(seq, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("climap") / "mono"
    assert run(seq, out) == 0
    return out


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


def _keyframe_lines(out: Path) -> list[list[str]]:
    lines = (out / "keyframes.txt").read_text().splitlines()
    assert lines[0].startswith("#"), "a header comment names the columns"
    return [ln.split() for ln in lines if ln.strip() and not ln.startswith("#")]


# ------------------------------------------------------------------ ground-truth-pose run ----
def test_groundtruth_run_writes_the_mapping_outputs(gt_out):
    names = {p.name for p in gt_out.iterdir()}
    for name in ("keyframes.txt", "keyframes", "eval.json", "stats.json", "scan_heatmap.png",
                 "trajectory.txt"):
        assert name in names, f"{name} missing from {sorted(names)}"
    assert not [n for n in names if n.startswith(".")], "staging leftovers"


def test_keyframes_txt_has_one_line_of_id_timestamp_and_pose_per_keyframe(gt_out):
    rows = _keyframe_lines(gt_out)
    files = sorted(p.name for p in (gt_out / "keyframes").iterdir())
    ids = [int(r[0]) for r in rows]
    assert rows and all(len(r) == 9 for r in rows), rows
    assert ids == list(range(len(rows)))
    kinds = ("idepth.npy", "var.npy", "idepth.png")
    assert files == sorted(f"{i}_{kind}" for i in ids for kind in kinds)
    first = [float(v) for v in rows[0][1:]]
    assert first[0] == pytest.approx(1e9), "the first frame's timestamp"
    assert first[1:] == pytest.approx([0, 0, 0, 0, 0, 0, 1]), "keyframe 0 is the world origin"
    for r in rows:
        q = np.array([float(v) for v in r[5:9]])
        assert abs(np.linalg.norm(q) - 1) < 1e-6


def test_keyframe_depth_arrays_are_float32_with_nan_where_there_is_no_estimate(gt_out):
    for kf_id in [int(r[0]) for r in _keyframe_lines(gt_out)]:
        idepth = np.load(gt_out / "keyframes" / f"{kf_id}_idepth.npy")
        var = np.load(gt_out / "keyframes" / f"{kf_id}_var.npy")
        for a in (idepth, var):
            assert a.dtype == np.float32 and a.shape == (H, W)
        none = np.isnan(idepth)
        assert np.array_equal(none, np.isnan(var)), "idepth and var agree on where there is none"
        assert np.all(np.isfinite(idepth[~none])) and np.all(var[~none] > 0)
        assert np.all(np.isfinite(var[~none]))
        assert 0.2 < 1 - none.mean() < 0.9, f"coverage {1 - none.mean():.3f}"
        png = cv2.imread(str(gt_out / "keyframes" / f"{kf_id}_idepth.png"), cv2.IMREAD_UNCHANGED)
        # the image with a colour bar and a caption around it (host/plots.py)
        assert png is not None and png.ndim == 3 and png.shape[0] >= H and png.shape[1] >= W


def test_eval_json_has_the_depth_section_per_keyframe(gt_out):
    ev = _json(gt_out / "eval.json")
    depth = ev["depth"]
    assert depth["overall"]["metric"] is True and "missing" in ev["trajectory"]  # one layout
    per_kf = depth["keyframes"]
    assert [k["id"] for k in per_kf] == [int(r[0]) for r in _keyframe_lines(gt_out)]
    for k in per_kf:
        assert 0 < k["coverage"] < 1
        assert 0 <= k["rel_err_median"] <= k["rel_err_p90"]
        # ground-truth poses, 9 updates: median ~1 %, p90 ~6 % (measured); a metric map
        assert k["rel_err_median"] < 0.05 and k["scale_applied"] == 1.0
    idepth = np.load(gt_out / "keyframes" / "0_idepth.npy")
    assert per_kf[0]["coverage"] == pytest.approx(np.isfinite(idepth).mean())


def test_stats_json_has_per_update_statistics(gt_out):
    stats = _json(gt_out / "stats.json")
    updates = [m for m in stats["map_updates"] if m["kind"] == "update"]
    assert len(updates) == FRAMES - 1 == stats["summary"]["map_updates"]
    assert [m["frame_index"] for m in updates] == list(range(1, FRAMES))
    for m in updates:
        s = m["stats"]
        assert m["ms"] > 0 and s["ms"] == m["ms"]
        hist = s["scan_steps_histogram"]
        assert len(hist) == codes.MAX_STEPS + 1 and sum(hist) == W * H
        assert s["scanned"] == sum(hist[1:]) > 0
        assert set(s["outcomes"]) == set(codes.OP_NAMES)
        assert sum(s["outcomes"].values()) == W * H
        assert s["pixels_checked"] == W * H - s["outcomes"]["none"]
        assert s["successes"] == s["outcomes"]["created"] + s["outcomes"]["updated"] > 0
    assert stats["summary"]["map_ms"]["median"] > 0
    assert stats["run"]["pose_source"] == "groundtruth"
    assert set(stats["run"]["mapping_params"]) == set(MAPPING_PARAMS.params)


def test_scan_heatmap_is_an_image_of_the_keyframe_size_with_a_scale_bar(gt_out):
    img = cv2.imread(str(gt_out / "scan_heatmap.png"), cv2.IMREAD_UNCHANGED)
    assert img is not None and img.ndim == 3 and img.shape[1] > W and img.shape[0] > H
    assert img.std() > 0, "not a blank image"


# -------------------------------------------------------------------------- monocular run ----
def test_monocular_run_writes_a_trajectory_line_per_frame(mono_out):
    lines = [ln for ln in (mono_out / "trajectory.txt").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    assert len(lines) == FRAMES and all(len(ln.split()) == 8 for ln in lines)
    stamps = [float(ln.split()[0]) for ln in lines]
    assert stamps == sorted(stamps)


def test_monocular_eval_json_has_a_sim3_trajectory_section(mono_out):
    ev = _json(mono_out / "eval.json")
    tr = ev["trajectory"]
    assert tr["align"] == "sim3" and tr["n_gt_matched"] == FRAMES
    assert tr["ate_scale"] > 0 and np.isfinite(tr["ate_rmse"])
    # measured 2.6 mm over these 10 frames (the map starts from random depth): about 2x
    assert tr["ate_rmse"] < 0.005, f"ATE RMSE {tr['ate_rmse'] * 1e3:.2f} mm"
    assert ev["depth"]["overall"]["metric"] is False
    assert ev["depth"]["keyframes"][0]["scale_applied"] > 0


# ------------------------------------------------------------------------------- errors ----
def test_groundtruth_poses_with_dataset_depth_is_a_clean_error(seq, tmp_path, capfd):
    out = tmp_path / "out"
    rc = run(seq, out, "--pose-source", "groundtruth", "--depth-source", "dataset")
    assert_clean_error(rc, capfd, out, "--depth-source dataset", "--pose-source groundtruth")


def test_groundtruth_poses_without_groundtruth_txt_is_a_clean_error(seq, tmp_path, capfd):
    copy = tmp_path / "nogt"
    shutil.copytree(seq, copy)
    (copy / "groundtruth.txt").unlink()
    out = tmp_path / "out"
    assert_clean_error(run(copy, out, "--pose-source", "groundtruth"), capfd, out,
                       str(copy), "groundtruth.txt", "--pose-source groundtruth")


@pytest.mark.parametrize("param, needles", [
    ("NOPE=1", ("--map-param", "unknown mapping parameter 'NOPE'", "MAP_UNROLL")),
    ("MAP_UNROLL=3", ("--map-param", "MAP_UNROLL = '3' is not allowed", "1, 2, 4, 8, 16")),
    ("MAP_MAX_WIDTH=100", ("MAP_MAX_WIDTH = '100' is not allowed",)),
    ("MAP_VARIANT=pipelined", ("MAP_VARIANT = 'pipelined' is not allowed", "dataflow, fused")),
    ("MAP_CU", ("--map-param expects NAME=VALUE", "'MAP_CU'")),
])
def test_invalid_map_param_is_a_clean_error(seq, tmp_path, capfd, param, needles):
    out = tmp_path / "out"
    assert_clean_error(run(seq, out, "--map-param", param), capfd, out, *needles)


def test_tracking_parameter_given_as_map_param_is_refused(seq, tmp_path, capfd):
    out = tmp_path / "out"
    assert_clean_error(run(seq, out, "--map-param", "TRACK_CU=1"), capfd, out,
                       "unknown mapping parameter 'TRACK_CU'")


def test_width_above_map_max_width_is_a_clean_error(seq, tmp_path, capfd):
    out = tmp_path / "out"
    rc = run(seq, out, "--pose-source", "groundtruth", "--map-param", "MAP_MAX_WIDTH=320")
    assert_clean_error(rc, capfd, out, "640", "MAP_MAX_WIDTH=320", "--map-param MAP_MAX_WIDTH")


# ------------------------------------------------------------------------ bench, params ----
def test_bench_mapping_json_prints_one_object_with_the_timing_keys(seq, capfd):
    rc = main(["bench", "--what", "mapping", str(seq), "--frames", "3", "--reference-frames", "1",
               "--json"])
    assert rc == 0
    out = capfd.readouterr().out.strip()
    assert len(out.splitlines()) == 1
    result = json.loads(out)
    assert isinstance(result, dict) and result["what"] == "mapping"
    for key in BENCH_KEYS:
        assert key in result, key
    assert isinstance(result["device"], str) and result["device"]
    assert result["updates"] == 3 and result["reference_updates"] == 1
    assert result["input_size"] == f"{W}x{H}" and result["max_steps"] == codes.MAX_STEPS


def _bench_compare(seq, capfd, *variants: str) -> list[dict]:
    argv = ["bench", "--what", "mapping", str(seq), "--frames", "3", "--reference-frames", "0",
            "--repeats", "2", "--json"]
    for v in variants:
        argv += ["--compare", v]
    assert main(argv) == 0
    result = json.loads(capfd.readouterr().out.strip())
    return result["compare"]


def test_bench_compare_runs_every_variant_and_finds_them_identical(seq, capfd):
    """Parameters that must not change the result (MAP_CU, MAP_GATHER, the variant) and a kernel
    tree given as a directory: every variant is timed on every captured update and reported
    byte-for-byte identical to the first."""
    from lsdflow.resources import kernel_dir

    KERNEL_DIR = kernel_dir()

    got = _bench_compare(seq, capfd, "base=MAP_VARIANT=fused", "cu1=MAP_CU=1,MAP_VARIANT=fused",
                         "gather=MAP_GATHER=1,MAP_VARIANT=fused", f"tree=MAP_VARIANT=fused@{KERNEL_DIR}")
    assert [c["label"] for c in got] == ["base", "cu1", "gather", "tree"]
    for c in got:
        assert len(c["ms_per_update_min"]) == 3 and all(t > 0 for t in c["ms_per_update_min"])
        assert c["ms_sum_of_min"] == pytest.approx(sum(c["ms_per_update_min"]), abs=0.01)
        assert c["identical_to_first"], c["label"]
    assert got[1]["params"]["MAP_CU"] == 1 and got[2]["params"]["MAP_GATHER"] == 1
    assert got[3]["kernels"] == str(KERNEL_DIR) and got[0]["kernels"] is None


def test_bench_compare_reports_a_kernel_tree_whose_results_differ(seq, capfd, tmp_path):
    """The identity check is not vacuous: a tree whose hole filling is switched off differs."""
    from lsdflow.resources import kernel_dir

    KERNEL_DIR = kernel_dir()

    tree = tmp_path / "kernels"
    shutil.copytree(KERNEL_DIR, tree)
    fill = tree / "mapping" / "fill.cl"
    text = fill.read_text()
    assert "if (!u.fill ||" in text
    fill.write_text(text.replace("if (!u.fill ||", "if (1 ||"))
    got = _bench_compare(seq, capfd, "base=MAP_VARIANT=fused", f"nofill=MAP_VARIANT=fused@{tree}")
    assert got[0]["identical_to_first"]
    assert not got[1]["identical_to_first"] and got[1]["first_differing_update"] is not None


@pytest.mark.parametrize("spec, needles", [
    ("nolabel", ["--compare expects LABEL="]),
    ("=MAP_CU=1", ["--compare expects LABEL="]),
    ("a=MAP_CU=9", ["--compare a", "MAP_CU", "1, 2, 3"]),
    ("a=MAP_BOGUS=1", ["--compare a", "unknown mapping parameter 'MAP_BOGUS'"]),
    ("a=MAP_FIXED_POINT=1", ["--compare a", "MAP_FIXED_POINT must stay 0"]),
    ("a=@/nonexistent/kernels", ["--compare a", "/nonexistent/kernels/mapping/", "laid out like kernels/"]),
])
def test_bench_compare_bad_variant_is_a_clean_error_before_any_work(seq, capfd, spec, needles):
    rc = main(["bench", "--what", "mapping", str(seq), "--frames", "3", "--compare", spec])
    assert_clean_error(rc, capfd, None, *needles)


def test_bench_compare_twice_the_same_label_is_refused(seq, capfd):
    rc = main(["bench", "--what", "mapping", str(seq), "--compare", "a=", "--compare", "a=MAP_CU=1"])
    assert_clean_error(rc, capfd, None, "label 'a' is used twice")


def test_bench_compare_is_for_mapping_only(seq, capfd):
    rc = main(["bench", "--what", "tracking", str(seq), "--compare", "a="])
    assert_clean_error(rc, capfd, None, "--compare is for --what mapping")


def test_params_prints_the_mapping_table(capfd):
    assert main(["params", "--what", "mapping"]) == 0
    out = capfd.readouterr().out
    lines = out.splitlines()
    assert lines[0].startswith("| parameter | default | allowed | meaning |")
    for p in MAPPING_PARAMS:
        row = [ln for ln in lines if ln.startswith(f"| `{p.name}` |")]
        assert len(row) == 1, p.name
        assert f"| {p.default} |" in row[0]
    assert "TRACK_" not in out
