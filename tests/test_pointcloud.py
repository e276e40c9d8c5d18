"""The semi-dense map export (lsdflow.pointcloud): back-projection into the world, the viewer's
variance and support filter, and the binary PLY file (read back with a small reader here)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from lsdflow.camera import Camera
from lsdflow.lie import Sim3, so3_exp
from lsdflow.pointcloud import (
    PLY_VERTEX, keyframe_points, map_points, ply_bytes, write_ply,
)

CAM = Camera(40, 30, 50.0, 52.0, 19.5, 14.5)


@dataclass
class KF:
    pose: Sim3
    idepth: np.ndarray
    var: np.ndarray
    image: np.ndarray


def read_ply(data: bytes) -> np.ndarray:
    """A minimal reader for the binary little-endian vertex files written here."""
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    n = None
    props = []
    for line in header[2:]:
        f = line.split()
        if f[0] == "element":
            assert f[1] == "vertex"
            n = int(f[2])
        elif f[0] == "property":
            props.append((f[2], {"float": "<f4", "uchar": "u1"}[f[1]]))
    dtype = np.dtype(props)
    body = data[end:]
    assert len(body) == n * dtype.itemsize
    return np.frombuffer(body, dtype=dtype)


def _plane(depth=2.0, var=1e-6):
    h, w = CAM.height, CAM.width
    image = np.arange(h * w, dtype=np.float32).reshape(h, w) % 256
    return (np.full((h, w), 1.0 / depth, np.float32), np.full((h, w), var, np.float32), image)


def test_plane_at_known_depth_back_projects_to_the_world():
    idepth, var, image = _plane(2.0)
    pose = Sim3(so3_exp([0.1, -0.2, 0.3]), [1.0, 2.0, -0.5], s=1.5)
    pts, grey = keyframe_points(idepth, var, image, CAM, pose)
    h, w = idepth.shape
    assert len(pts) == (h - 2) * (w - 2)                       # all but the border
    ys, xs = np.mgrid[1:h - 1, 1:w - 1]
    cam = np.stack([(xs - CAM.cx) / CAM.fx * 2.0, (ys - CAM.cy) / CAM.fy * 2.0,
                    np.full(xs.shape, 2.0)], axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(pts, pose.act(cam), rtol=0, atol=1e-6)
    # In the camera frame the points lie on z = 2 (the plane), and the grey values follow.
    np.testing.assert_allclose(pose.inverse().act(pts)[:, 2], 2.0, atol=1e-6)
    np.testing.assert_array_equal(grey, image[1:-1, 1:-1].reshape(-1).astype(np.uint8))


def test_variance_filter_scaled_and_absolute():
    # depth 2: sigma^2 d^4 = 16 sigma^2. Scaled bound 1e-3 -> sigma^2 <= 6.25e-5.
    idepth, var, image = _plane(2.0)
    var[10:20, 10:20] = 7e-5                                   # just above: dropped
    var[5, 5] = 6e-5                                           # just below: kept
    pts, _ = keyframe_points(idepth, var, image, CAM, Sim3(), min_near_support=0)
    assert len(pts) == 38 * 28 - 100
    # Absolute bound 1e-1 with scale 20: sigma^2 16 * 400 <= 0.1 -> sigma^2 <= 1.56e-5.
    idepth, var, image = _plane(2.0, var=2e-5)
    assert len(keyframe_points(idepth, var, image, CAM, Sim3(s=1.0))[0]) == 38 * 28
    assert len(keyframe_points(idepth, var, image, CAM, Sim3(s=20.0))[0]) == 0


def test_near_support_removes_isolated_points_and_invalid_pixels_are_skipped():
    h, w = CAM.height, CAM.width
    idepth = np.full((h, w), np.nan, np.float32)
    var = np.full((h, w), np.nan, np.float32)
    image = np.zeros((h, w), np.float32)
    idepth[5, 5], var[5, 5] = 0.5, 1e-6                        # isolated
    idepth[10:13, 10:13], var[10:13, 10:13] = 0.5, 1e-6        # a 3x3 patch: centre has 9
    idepth[20:22, 20:25], var[20:22, 20:25] = -0.3, 1e-6       # negative inverse depth
    pts, _ = keyframe_points(idepth, var, image, CAM, Sim3())
    assert len(pts) == 1                                       # only the patch's centre (9 >= 7)
    np.testing.assert_allclose(pts[0], [(11 - CAM.cx) / CAM.fx * 2, (11 - CAM.cy) / CAM.fy * 2, 2],
                               atol=1e-6)
    pts, _ = keyframe_points(idepth, var, image, CAM, Sim3(), min_near_support=0)
    assert len(pts) == 10
    # A neighbour at a different depth (beyond sqrt(2 sigma^2)) does not support.
    idepth[10, 10] = 0.6
    assert len(keyframe_points(idepth, var, image, CAM, Sim3(), min_near_support=9)[0]) == 0


def test_write_ply_file_parses_and_matches(tmp_path):
    a = KF(Sim3(), *_plane(2.0))
    b = KF(Sim3(so3_exp([0, 0.5, 0]), [3.0, 0, 0], s=2.0), *_plane(4.0, var=1e-7))
    none = KF(Sim3(), None, None, None)                        # a keyframe without depth yet
    path = tmp_path / "map.ply"
    n = write_ply(path, [a, none, b], camera=CAM)
    data = path.read_bytes()
    rec = read_ply(data)
    assert n == len(rec) == 2 * 38 * 28
    pts, grey = map_points([a, b], camera=CAM)
    np.testing.assert_array_equal(rec["x"], pts[:, 0].astype(np.float32))
    np.testing.assert_array_equal(rec["z"], pts[:, 2].astype(np.float32))
    np.testing.assert_array_equal(rec["red"], grey)
    np.testing.assert_array_equal(rec["green"], rec["blue"])
    assert rec.dtype.itemsize == PLY_VERTEX.itemsize == 15
    assert [p.name for p in tmp_path.iterdir()] == ["map.ply"]  # no temporary left
    assert write_ply(tmp_path / "skip.ply", [a, b], camera=CAM, skip_first=1) == 38 * 28


def test_empty_map_and_bad_input(tmp_path):
    path = tmp_path / "empty.ply"
    assert write_ply(path, [], camera=CAM) == 0
    assert len(read_ply(path.read_bytes())) == 0
    idepth, var, image = _plane()
    with pytest.raises(ValueError, match="same shape"):
        keyframe_points(idepth, var[:-1], image, CAM, Sim3())
    with pytest.raises(ValueError, match="camera"):
        keyframe_points(idepth, var, image, Camera(20, 30, 50, 50, 9.5, 14.5), Sim3())
    with pytest.raises(ValueError, match="finite"):
        ply_bytes(np.array([[np.nan, 0, 0]]), np.zeros(1, np.uint8))
    with pytest.raises(ValueError, match="camera"):
        map_points([KF(Sim3(), idepth, var, image)])           # no camera anywhere


def test_store_keyframes_are_accepted(tmp_path):
    from lsdflow.keyframes import Keyframe
    idepth, var, image = _plane(2.0)
    idepth[:, :20] = var[:, :20] = np.nan                       # no estimate on the left half
    kf = Keyframe(0, 0, 0.0, Sim3(t=[0.0, 0.0, 1.0]), image=image, idepth=idepth, var=var)
    n = write_ply(tmp_path / "map.ply", [kf], camera=CAM)
    rec = read_ply((tmp_path / "map.ply").read_bytes())
    # Columns 20..38 survive; column 20 has only 6 supporting neighbours (its left ones are gone).
    assert n == len(rec) == 28 * 18
    np.testing.assert_allclose(rec["z"], 3.0, atol=1e-6)
