"""Stage 2 alone (kernels/tracking/project.cl) against host/reference/tracking/project.py.

Input: the reference read stage's points for every slot (padding included). Output: both
channels, compared lane by lane, bit for bit in every field (the same float32 operations in
the same order, FP_CONTRACT OFF: on PoCL nothing else is right).
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.cltypes import camera_arg, pose_arg
from lsdflow.lie import so3_exp
from lsdflow.reference.tracking import track_project, track_read
from lsdflow.tracking.project import TrackProject

from .conftest import assert_fields, pad_slots, run_stage, small_motion, tracking_defines

POSES = {
    "small": small_motion(),
    # a tenth of a radian and a 0.3 translation: about a third of the points leave the image
    "large": (so3_exp([0.05, 0.08, -0.03]).astype(np.float32),
              np.array([0.3, -0.1, 0.2], np.float32)),
}


def _run_project(runtime, camera, keypoints, pose, unroll, cu):
    R, t = pose
    px, pv, n_blk = pad_slots(*keypoints, cu, unroll)
    points, _ = track_read(px, pv)
    program = runtime.program("tracking/pipeline.cl", tracking_defines(unroll, cu))
    out = run_stage(runtime, TrackProject, program, cu, unroll, n_blk,
                    {"ch_read_to_project": points},
                    {"T": pose_arg(R, t), "cam": camera_arg(camera)})
    return points, out, track_project(points, R, t, camera)


@pytest.mark.parametrize("pose_name", sorted(POSES))
@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 16])
def test_project_matches_reference(runtime, camera, keypoints, unroll, cu, pose_name):
    points, out, (uv, warped) = _run_project(runtime, camera, keypoints, POSES[pose_name],
                                             unroll, cu)
    assert_fields(out["ch_project_to_interp"], uv, "ch_project_to_interp")
    assert_fields(out["ch_project_to_residual"], warped, "ch_project_to_residual")


def test_project_inputs_cover_every_rejection_path(camera, keypoints):
    """The edge keypoints do what they are meant to (so the comparison above exercises them)."""
    R, t = small_motion()
    points, _ = track_read(*keypoints)
    uv, warped = track_project(points, R, t, camera)
    valid = uv["valid"] != 0
    behind = points["z"] < 0
    assert np.any(valid & behind), "a point behind the camera that projects inside"
    assert np.any(~valid & np.isnan(points["x"])), "a NaN point"
    assert np.any(~valid & np.isinf(points["z"])), "an inf point"
    padding = (points["idepth"] == 0) & np.isfinite(points["x"])
    assert np.any(padding) and not np.any(valid & padding), "padding lanes stay invalid"
    assert 0 < np.count_nonzero(~valid) < len(points) // 4


def test_project_invalid_lanes_carry_the_safe_address(runtime, camera, keypoints):
    _, out, (uv, _) = _run_project(runtime, camera, keypoints, POSES["large"], 16, 2)
    got = out["ch_project_to_interp"]
    invalid = got["valid"] == 0
    assert np.count_nonzero(invalid) > 0
    assert np.all(got["u"][invalid] == 2.0) and np.all(got["v"][invalid] == 2.0)
    warped = out["ch_project_to_residual"][invalid]
    assert np.all(warped["z"] == 1.0) and np.all(warped["usage"] == 0.0)
    assert np.all(warped["x"] == 0.0) and np.all(warped["y"] == 0.0)


def _on_bound(f: float, c: float, target: float, other: float) -> np.float32:
    """A float32 coordinate x with f32(f) * (x / 1) + f32(c) == target exactly (identity pose,
    z = 1), found by stepping ulps from the real solution; the other coordinate sits inside."""
    f, c, target = np.float32(f), np.float32(c), np.float32(target)
    x = np.float32((float(target) - float(c)) / float(f))
    for _ in range(200):
        got = f * (x / np.float32(1)) + c
        if got == target:
            return x
        x = np.nextafter(x, np.float32(np.inf) if got < target else np.float32(-np.inf))
    raise AssertionError(f"no float32 lands exactly on {target}")


def test_project_points_exactly_on_the_bounds(runtime, camera):
    """Points that project exactly onto u = 1, v = 1, u = w - 2 and v = h - 2 are outside
    (strict comparisons, facts 4.3); a point an ulp inside each bound is inside. Held to the
    reference bit for bit, so a '>' that became '>=' (or '<' '<=') in the kernel fails here."""
    w, h = camera.width, camera.height
    xs = [_on_bound(camera.fx, camera.cx, t, 0) for t in (1.0, w - 2.0)]
    ys = [_on_bound(camera.fy, camera.cy, t, 0) for t in (1.0, h - 2.0)]
    mid_x = np.float32((w / 2 - camera.cx) / camera.fx)
    mid_y = np.float32((h / 2 - camera.cy) / camera.fy)
    rows = [(x, mid_y) for x in xs] + [(mid_x, y) for y in ys]
    def step_inside(x, f, c, toward):
        """The next float32 after x, toward the image centre, whose projection moves."""
        f, c, start = np.float32(f), np.float32(c), np.float32(f) * x + np.float32(c)
        while np.float32(f) * x + c == start:
            x = np.nextafter(x, np.float32(toward))
        return x

    inside = [(step_inside(xs[0], camera.fx, camera.cx, np.inf), mid_y),
              (step_inside(xs[1], camera.fx, camera.cx, -np.inf), mid_y),
              (mid_x, step_inside(ys[0], camera.fy, camera.cy, np.inf)),
              (mid_x, step_inside(ys[1], camera.fy, camera.cy, -np.inf))]
    xyzd = np.array([(x, y, 1.0, 1.0) for x, y in rows + inside], np.float32)
    iv = np.tile(np.array([[100.0, 1e-3]], np.float32), (len(xyzd), 1))
    identity = (np.eye(3, dtype=np.float32), np.zeros(3, np.float32))
    points, out, (uv, warped) = _run_project(runtime, camera, (xyzd, iv), identity, 4, 1)
    n = len(xyzd)
    assert list(uv["valid"][:n]) == [0, 0, 0, 0, 1, 1, 1, 1], "the inputs sit where meant"
    assert_fields(out["ch_project_to_interp"], uv, "ch_project_to_interp")
    assert_fields(out["ch_project_to_residual"], warped, "ch_project_to_residual")
