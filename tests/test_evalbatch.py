"""lsdflow eval: one run per sequence, a summary row each, failures reported; Ray gives the same.

Two tiny rendered sequences (160x128, 6 frames) and one that cannot be read (an empty folder).
"""
from __future__ import annotations

import csv
import json

import pytest

from lsdflow.cli import main
from lsdflow.evalbatch import names_for

NUMBERS = ("frames", "frames_tracked", "lost_frames", "keyframes", "ate_rmse_m",
           "depth_rel_err_median", "depth_rel_err_p90", "depth_coverage_mean")


@pytest.fixture(scope="module")
def seqs(tmp_path_factory):
    from lsdflow.synth import render_sequence

    root = tmp_path_factory.mktemp("eval")
    a = render_sequence(root / "xyz", frames=6, width=160, height=128, seed=0)
    b = render_sequence(root / "other" / "xyz", frames=6, width=160, height=128, seed=3)
    broken = root / "broken"
    broken.mkdir()
    return [a, b, broken]


@pytest.fixture(scope="module")
def in_process(seqs, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval-out") / "batch"
    rc = main(["eval", *map(str, seqs), "--out", str(out), "--quiet"])
    return rc, out


def test_names_are_unique():
    assert names_for(["a/xyz", "b/xyz", "c/fr1"]) == ["xyz", "xyz-2", "fr1"]


def test_every_sequence_gets_a_row_and_a_failure_is_reported(in_process, seqs, capsys):
    rc, out = in_process
    assert rc == 1                                           # one sequence failed
    rows = list(csv.DictReader((out / "summary.csv").open()))
    data = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in rows] == ["xyz", "xyz-2", "broken"]
    assert data["failed"] == ["broken"]
    bad = data["sequences"][2]
    assert bad["ok"] is False and "broken" in bad["error"]
    for r, seq in zip(data["sequences"][:2], seqs):
        assert r["ok"] and r["sequence"] == str(seq)
        assert r["frames"] == 6 and 1 <= r["frames_tracked"] <= 6 and r["fps"] > 0
        assert r["ate_rmse_m"] is not None and r["ate_rmse_m"] < 0.05
        assert r["depth_rel_err_median"] is not None
        assert (out / r["name"] / "trajectory.txt").is_file()
        assert (out / r["name"] / "stats.json").is_file()
    assert not (out / "broken").exists()                    # nothing half-written


def test_ray_mode_gives_the_same_rows(seqs, tmp_path):
    """Tracking on the sequences' depth (no mapping kernels to build in the Ray workers), once
    in-process and once as Ray tasks: the same rows."""
    ray = pytest.importorskip("ray")
    args = [str(seqs[0]), str(seqs[2]), "--depth-source", "dataset", "--quiet"]
    assert main(["eval", *args, "--out", str(tmp_path / "here")]) == 1
    try:
        assert main(["eval", *args, "--out", str(tmp_path / "ray"), "--ray", "local"]) == 1
    finally:
        ray.shutdown()
    local = json.loads((tmp_path / "here" / "summary.json").read_text())["sequences"]
    remote = json.loads((tmp_path / "ray" / "summary.json").read_text())["sequences"]
    assert [r["name"] for r in remote] == ["xyz", "broken"]
    for a, b in zip(local, remote):
        assert (a["name"], a["ok"], a["error"]) == (b["name"], b["ok"], b["error"])
        assert {k: a[k] for k in NUMBERS} == {k: b[k] for k in NUMBERS}
    assert remote[0]["ate_rmse_m"] is not None and remote[0]["depth_rel_err_median"] is None
    assert (tmp_path / "ray" / "xyz" / "trajectory.txt").is_file()
