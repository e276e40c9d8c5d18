"""Relocalisation and re-activation (facts 8.5-8.6, 9.4, 12; issue 9 item 4, issue 10) on one
rendered sequence: lsdflow.synth 'loop' motion (a 0.4 m circle), 320x240, 15 frames/s, the first
40 frames (120 degrees of the circle: the camera ends ~0.7 m from its start), rendered once.

* white frames (issue 10): ten saturated PNGs in the middle of a monocular mapping run through
  ``lsdflow run``: exactly those frames are lost (one pose line each, flagged), tracking resumes on
  the first frame after them (stats.json: the frame is relocalised, the relocalisation recorded),
  nothing is lost afterwards, and the ATE over the tracked frames, and over all of them with the
  lost stretch interpolated at the end, stays near the run without them;
* the camera covered (ten black frames) and then back at its start, near keyframe 0: the frames
  relocalise onto keyframe 0 (old and finished, not the keyframe of the loss), and their poses
  repeat the first pass's;
* re-activation restores the keyframe's full state: the hypotheses loaded back are the raw
  inverse depth, variance, validity and blacklist stored when it was finished, and the tracking
  depth after re-activation is the keyframe's final depth.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.cli import main
from lsdflow.datasets import open_sequence
from lsdflow.evaluate import evaluate_trajectory
from lsdflow.mapper import (REACT_BLACKLISTED_VAR, REACT_INVALID_VAR, ReactivationData,
                            reactivated_records)
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.synth import render_sequence
from lsdflow.system import build_system

FRAMES, FPS = 40, 15.0
#: white frames WHITE_FROM .. WHITE_FROM + 9 (in the initialisation phase: keyframe 1 is a few
#: frames old, no keyframe but the first is finished)
WHITE_FROM = 15
#: ATE (Sim(3)-aligned) of the monocular run: measured 30.6 mm without the white frames, and with
#: them 29.5 mm over the 30 tracked frames and 28.8 mm over all 40 (the lost ones interpolated at
#: the end; 53.3 mm with the last pose kept) on 2026-12-17 (AMD EPYC, PoCL 3.0); bounds 1.4x the
#: run without them
WHITE_TRACKED_ATE_MAX_M = 0.0429
WHITE_ALL_ATE_MAX_M = 0.0429
#: covered camera: frames COVER_FROM .. COVER_FROM + 9 are black, then the images of frames
#: 0 .. BACK - 1 are shown again (the camera is back at its start)
COVER_FROM, BACK = 36, 20
#: those frames' positions against the first pass's (map units, ~metres): measured max 14.0 mm
#: relocalised on keyframe 0 (34 mm when they resumed on the keyframe of the loss, before the best
#: candidate was chosen) on 2026-12-17 (AMD EPYC, PoCL 3.0); bound 1.4x
BACK_POSE_GAP_MAX = 0.0196


@pytest.fixture(scope="module")
def runtime():
    from lsdflow.opencl import Runtime
    return Runtime()


@pytest.fixture(scope="module")
def loop_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("reloc") / "seq"
    render_sequence(path, frames=FRAMES, motion="loop", width=320, height=240, fps=FPS)
    return path


def with_white_frames(src: Path, dst: Path, first: int, n: int = 10) -> Path:
    """A copy of the TUM-layout sequence ``src`` whose rgb images ``first .. first + n - 1`` are
    saturated white (255)."""
    shutil.copytree(src, dst)
    names = [ln.split()[1] for ln in (dst / "rgb.txt").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    for name in names[first:first + n]:
        img = cv2.imread(str(dst / name), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(dst / name), np.full_like(img, 255))
    return dst


def test_monocular_run_recovers_after_ten_white_frames(loop_path, tmp_path):
    seq_path = with_white_frames(loop_path, tmp_path / "white", WHITE_FROM)
    out = tmp_path / "out"
    assert main(["run", str(seq_path), "--out", str(out), "--quiet"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    frames = stats["frames"]
    assert [f["index"] for f in frames] == list(range(FRAMES)), "one pose line per frame"
    white = range(WHITE_FROM, WHITE_FROM + 10)
    assert [f["index"] for f in frames if f["lost"]] == list(white), \
        "the white frames are lost, and only they"
    resumed = frames[WHITE_FROM + 10]
    assert resumed["relocalised"] and not resumed["lost"], "resumes on the first frame after them"
    assert [(r["frame"], r["searched_frame"]) for r in stats["relocalisations"]] == \
        [(WHITE_FROM + 10, WHITE_FROM + 10)], "lock-step: the search is part of the frame"
    traj = np.loadtxt(out / "trajectory.txt")
    assert len(traj) == FRAMES
    lost = np.array([f["lost"] for f in frames])
    # the lost stretch, interpolated between the tracked frames around it, moves steadily away
    # from the last frame before it
    a = traj[WHITE_FROM - 1, 1:4]
    steps = np.linalg.norm(traj[WHITE_FROM:WHITE_FROM + 11, 1:4] - a, axis=1)
    assert np.all(np.diff(steps) > 0) and steps[0] > 0
    seq = open_sequence(seq_path)
    gt = seq.groundtruth_for(traj[:, 0])
    ok = ~lost
    ev = evaluate_trajectory(traj[ok, 0], traj[ok, 1:], traj[ok, 0], gt[ok], align="sim3")
    assert ev["ate_rmse"] < WHITE_TRACKED_ATE_MAX_M
    ev = evaluate_trajectory(traj[:, 0], traj[:, 1:], traj[:, 0], gt, align="sim3")
    assert ev["ate_rmse"] < WHITE_ALL_ATE_MAX_M


def test_realtime_relocalises_in_the_background(loop_path, tmp_path):
    """Real-time mode: the candidate search runs in the relocaliser thread; the frame it searched
    is flagged lost at once (tracking takes the next frames meanwhile), and tracking resumes on a
    later frame from its answer. (Timing-dependent: how many frames that takes is not asserted.)"""
    seq_path = with_white_frames(loop_path, tmp_path / "white", WHITE_FROM)
    out = tmp_path / "out"
    assert main(["run", str(seq_path), "--out", str(out), "--quiet", "--realtime"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    frames = stats["frames"]
    assert [f["index"] for f in frames] == list(range(FRAMES)), "one pose line per frame"
    assert all(f["lost"] for f in frames[WHITE_FROM:WHITE_FROM + 10])
    relocs = stats["relocalisations"]
    assert relocs, "tracking resumed"
    first = relocs[0]
    assert WHITE_FROM + 10 <= first["searched_frame"] < first["frame"]
    assert frames[first["searched_frame"]]["lost"] and frames[first["frame"]]["relocalised"]
    assert not frames[-1]["lost"]


def test_background_search_answers_a_later_frame_and_holds_off_reinitialisation(runtime, loop_path):
    """The relocaliser thread made deterministic (lock-step, waited for after every frame), with
    dataset depth: the first frame after the white ones is searched in the background (flagged
    lost, and not re-initialised as a keyframe at the stale pose although it has depth and
    texture: the answer may still be a known keyframe); tracking resumes on the next frame from
    that answer."""
    from lsdflow.system import BackgroundRelocaliser

    seq = open_sequence(loop_path)
    system = build_system(runtime, seq.camera, "track", "dataset")
    system.relocaliser = BackgroundRelocaliser(runtime, None, system.tracker)
    for i in range(FRAMES):
        f = seq[i]
        if WHITE_FROM <= i < WHITE_FROM + 10:
            f = dataclasses.replace(f, image=np.full_like(f.image, 255))
        system.process(f)
        system.relocaliser.wait()
    system.close()
    recs = system.records
    end = WHITE_FROM + 10
    assert [r.index for r in recs if r.lost] == list(range(WHITE_FROM, end + 1))
    assert not any(r.reinitialised for r in recs), "no keyframe at the stale pose"
    assert [(r["frame"], r["searched_frame"]) for r in system.relocalisations] == [(end + 1, end)]
    assert recs[end + 1].relocalised


@pytest.fixture(scope="module")
def covered_run(runtime, loop_path):
    """A monocular run: frames 0 .. COVER_FROM - 1, ten black frames, then the images of frames
    0 .. BACK - 1 again (new indices and timestamps). Every re-activation is observed: the stored
    state before it, the map's records and tracking depth right after it."""
    seq = open_sequence(loop_path)

    def frame(i):
        if i < COVER_FROM:
            return seq[i]
        f = seq[i - COVER_FROM - 10] if i >= COVER_FROM + 10 else seq[COVER_FROM - 1]
        f = dataclasses.replace(f, index=i, timestamp=seq[0].timestamp + i / FPS)
        if i < COVER_FROM + 10:
            f = dataclasses.replace(f, image=np.zeros_like(f.image))
        return f

    system = build_system(runtime, seq.camera, "track", "mapping")
    mapper = system.depth_source
    seen = []
    reactivate = mapper._reactivate

    def spy(current, kf):
        stored = copy.deepcopy(mapper.reactivation.get(kf.id))
        reactivate(current, kf)
        assert mapper.depth.reactivated, "its stereo updates are a re-activated keyframe's"
        seen.append((kf.id, stored, mapper.depth.host_records(), mapper.depth.host_depth(),
                     kf.idepth.copy(), kf.var.copy()))

    mapper._reactivate = spy
    first, loss_kf = {}, None
    for i in range(COVER_FROM + 10 + BACK):
        if i == COVER_FROM:
            loss_kf = system.keyframe.id
        system.process(frame(i))
        if i < BACK:
            first[i] = system.store.world_pose(i)
    system.close()
    return system, first, loss_kf, seen


def test_covered_camera_back_near_an_old_keyframe_relocalises_onto_it(covered_run):
    system, first, loss_kf, _ = covered_run
    recs = system.records
    assert len(recs) == len(system.store.frames) == COVER_FROM + 10 + BACK
    lost = [r.index for r in recs if r.lost]
    assert lost == list(range(COVER_FROM, COVER_FROM + 10))
    back = COVER_FROM + 10
    assert system.relocalisations and system.relocalisations[0]["frame"] == back
    assert system.relocalisations[0]["keyframe"] == 0 != loss_kf, \
        "relocalised onto the old keyframe the camera came back to, not the keyframe of the loss"
    assert recs[back].relocalised and recs[back].keyframe_id == 0
    for i in range(back, back + BACK):
        gap = np.linalg.norm(system.store.world_pose(i).t - first[i - back].t)
        assert gap < BACK_POSE_GAP_MAX, (i, gap)


def test_reactivation_restores_the_finished_keyframes_state(covered_run):
    _, _, _, seen = covered_run
    assert seen and seen[0][0] == 0, "keyframe 0 was re-activated"
    for kf_id, stored, records, (idepth, var), final_idepth, final_var in seen:
        assert stored is not None, f"keyframe {kf_id} kept its state when it was finished"
        was = stored.var > 0
        valid = records["valid"] != 0
        assert was.sum() > 1000
        # the hypotheses are the stored ones (raw inverse depth, variance, validity, blacklist);
        # the one regularisation of facts 8.6 may only remove some
        assert not np.any(valid & ~was)
        assert valid.sum() >= 0.99 * was.sum()
        for name in ("idepth", "var", "validity"):
            assert np.array_equal(records[name][valid], getattr(stored, name)[valid]), name
        assert np.array_equal(records["blacklisted"] <= -2, stored.var == REACT_BLACKLISTED_VAR)
        # the tracking depth is the keyframe's final depth where regularisation reaches (its
        # 5x5 window: not the outer 2-pixel frame), bit for bit but for a handful of pixels
        inner = np.zeros_like(was)
        inner[2:-2, 2:-2] = True
        has = np.isfinite(var)
        assert np.array_equal(has, valid & inner)
        assert np.array_equal(np.isfinite(final_var) & inner, was & inner)
        same = (idepth[has] == final_idepth[has]) & (var[has] == final_var[has])
        assert same.mean() > 0.999


def test_reactivation_data_round_trip_as_facts_8_5_and_8_6():
    """Host only: the stored data of valid, invalid and blacklisted pixels and what a
    re-activation loads from it."""
    rec = np.zeros((2, 3), MAP_RECORD)
    rec["valid"] = [[1, 1, 0], [0, 1, 0]]
    rec["blacklisted"] = [[0, -1, -2], [-1, -5, 0]]
    rec["validity"] = [[20, 7, 9], [0, 255, 3]]
    rec["idepth"] = [[0.5, 1.25, 3.0], [2.0, 0.75, 9.0]]
    rec["var"] = [[0.01, 0.2, 0.3], [0.1, 1e-4, 0.5]]
    rec["sidepth"], rec["svar"], rec["next_stereo"] = 0.6, 0.02, 17.0
    data = ReactivationData.from_records(rec)
    bl, inv = REACT_BLACKLISTED_VAR, REACT_INVALID_VAR
    np.testing.assert_array_equal(data.var, np.float32([[0.01, 0.2, bl], [inv, 1e-4, inv]]))
    assert data.validity.tolist() == [[20, 7, 0], [0, 255, 0]]
    assert data.index.tolist() == [0, 1, 2, 4], "kept sparse: hypotheses and blacklist marks"
    out = reactivated_records(data)
    assert out["valid"].tolist() == [[1, 1, 0], [0, 1, 0]]
    assert out["blacklisted"].tolist() == [[0, 0, -2], [0, 0, 0]]
    v = rec["valid"] != 0
    for name in ("idepth", "var", "validity"):
        assert np.array_equal(out[name][v], rec[name][v])
    assert np.all(out["sidepth"][v] == -1) and np.all(out["svar"][v] == -1)
    assert np.all(out["next_stereo"] == 0) and np.all(out["idepth"][~v] == 0)
