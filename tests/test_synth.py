"""Tests of the synthetic sequence renderer (host/synth.py).

The renderer is the ground truth of the tracking and mapping tests, so it is checked against
independent references: a brute-force first-hit ray caster over all faces for the depth, a
depth-and-pose warp for photometric consistency, and a separate quaternion-to-matrix formula.
"""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow import synth
from lsdflow.errors import InputError

CAM = synth.PinholeCamera()


@pytest.fixture(scope="module")
def scene() -> synth.Scene:
    return synth.make_scene(0)


@pytest.fixture(scope="module")
def first_frame(scene: synth.Scene) -> tuple[np.ndarray, np.ndarray]:
    return synth.render(scene, np.eye(4), CAM)


def _quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rotation_angle_deg(r: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x0 = np.minimum(np.floor(x).astype(int), img.shape[1] - 2)
    y0 = np.minimum(np.floor(y).astype(int), img.shape[0] - 2)
    a, b = x - x0, y - y0
    return (img[y0, x0] * (1 - a) * (1 - b) + img[y0, x0 + 1] * a * (1 - b)
            + img[y0 + 1, x0] * (1 - a) * b + img[y0 + 1, x0 + 1] * a * b)


def _gradient_magnitude(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gx = (img[1:-1, 2:] - img[1:-1, :-2]) / 2.0
    gy = (img[2:, 1:-1] - img[:-2, 1:-1]) / 2.0
    return np.hypot(gx, gy), np.arctan2(gy, gx)


def _brute_force_depth(scene: synth.Scene, pose: np.ndarray, camera) -> np.ndarray:
    """Nearest positive plane hit over every face rectangle of the scene, per pixel centre."""
    h, w = camera.height, camera.width
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    d_cam = np.stack([(x - camera.cx) / camera.fx, (y - camera.cy) / camera.fy, np.ones_like(x)]).reshape(3, -1)
    d = pose[:3, :3] @ d_cam
    o = pose[:3, 3]
    best = np.full(d.shape[1], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for face in scene.faces:
            t = (face.offset - o[face.axis]) / d[face.axis]
            u = o[face.u_axis] + t * d[face.u_axis]
            v = o[face.v_axis] + t * d[face.v_axis]
            inside = (u >= face.lo[0]) & (u <= face.hi[0]) & (v >= face.lo[1]) & (v <= face.hi[1]) & (t > 0)
            best = np.where(inside & (t < best), t, best)
    return best.reshape(h, w)  # the camera-frame z of a d_cam with z = 1 is t


# ------------------------------------------------------------------------------------------
# Scene and determinism
# ------------------------------------------------------------------------------------------
def test_same_seed_gives_identical_scene_and_render(scene: synth.Scene,
                                                    first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    again = synth.make_scene(0)
    for a, b in zip(scene.faces, again.faces):
        assert np.array_equal(a.texture, b.texture), a.name
    image, depth = synth.render(again, np.eye(4), CAM)
    assert np.array_equal(image, first_frame[0])
    assert np.array_equal(depth, first_frame[1])


def test_different_seed_gives_different_scene(first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    other = synth.make_scene(1)
    image, depth = synth.render(other, np.eye(4), CAM)
    assert np.mean(np.abs(image - first_frame[0])) > 10.0
    assert not np.array_equal(depth, first_frame[1])


def test_boxes_stand_inside_the_room_apart_and_in_front_of_the_camera(scene: synth.Scene) -> None:
    for k, box in enumerate(scene.boxes):
        assert np.all(box.lo > scene.room.lo) and np.all(box.hi <= scene.room.hi), k
        assert box.lo[2] >= 1.5, k
        for other in scene.boxes[k + 1:]:
            assert np.any(box.hi <= other.lo) or np.any(other.hi <= box.lo), "boxes overlap"


# ------------------------------------------------------------------------------------------
# Depth
# ------------------------------------------------------------------------------------------
# max relative error measured 4.20e-8, 5.79e-8, 5.91e-8 (float32 rounding, ~1 ulp) on 2026-12-17
# (AMD EPYC, PoCL 3.0): bounds 1.43x, 1.47x, 1.44x
@pytest.mark.parametrize("motion,frame,bound", [("static", 0, 6e-8), ("circle", 25, 8.5e-8),
                                                ("rotate", 20, 8.5e-8)])
def test_depth_equals_brute_force_first_hit(scene: synth.Scene, motion: str, frame: int,
                                            bound: float) -> None:
    pose = synth.trajectory(motion, frame + 1)[frame]
    camera = synth.PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)
    depth = synth.render_depth(scene, pose, camera)
    expected = _brute_force_depth(scene, pose, camera)
    err = np.abs(depth - expected) / expected
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < bound, f"pixel {worst}: depth {depth[worst]} vs first hit {expected[worst]}"


def test_back_projected_depth_lies_on_a_scene_face(scene: synth.Scene) -> None:
    pose = synth.trajectory("xyz", 10)[9]
    depth = synth.render_depth(scene, pose, CAM)
    rng = np.random.default_rng(7)
    for x, y in zip(rng.integers(0, CAM.width, 200), rng.integers(0, CAM.height, 200)):
        z = float(depth[y, x])
        p = pose[:3, :3] @ np.array([(x - CAM.cx) / CAM.fx * z, (y - CAM.cy) / CAM.fy * z, z]) + pose[:3, 3]
        dist = min(abs(p[f.axis] - f.offset) for f in scene.faces if f.contains(p, tol=1e-5))
        # measured at most 2.3e-7 m on 2026-12-17 (AMD EPYC, PoCL 3.0): bound 1.43x
        assert dist < 3.3e-7, f"pixel ({x}, {y}): point {p} is {dist} m off every face"


def test_depth_is_valid_and_in_the_room_range(first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    depth = first_frame[1]
    assert depth.dtype == np.float32 and depth.shape == (480, 640)
    assert np.all(np.isfinite(depth))
    assert 1.5 < depth.min() < 2.0 and 3.9 < depth.max() <= 4.0 + 1e-6


# ------------------------------------------------------------------------------------------
# Image
# ------------------------------------------------------------------------------------------
def test_image_is_float_grey_in_a_sane_range(first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    image = first_frame[0]
    assert image.dtype == np.float32 and image.shape == (480, 640)
    assert image.min() >= 0.0 and image.max() <= 255.0
    assert 80.0 < image.mean() < 180.0 and image.std() > 25.0


def test_image_has_strong_gradients_in_varied_directions(first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    magnitude, angle = _gradient_magnitude(first_frame[0])
    strong = magnitude > 5.0
    assert strong.mean() > 0.25
    orientation = np.mod(angle[strong], np.pi)  # edge orientation, sign-free
    counts = np.histogram(orientation, bins=4, range=(-np.pi / 8, np.pi - np.pi / 8))[0]
    # 0 and 180 degrees fall in the first bin once the range is shifted by 22.5 degrees
    counts[0] += np.count_nonzero(orientation >= np.pi - np.pi / 8)
    assert np.all(counts > 0.1 * strong.sum()), counts


def test_image_has_some_flat_regions(first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    magnitude, _ = _gradient_magnitude(first_frame[0])
    assert (magnitude < 1.0).mean() > 0.05


def test_image_changes_smoothly_with_sub_millimetre_motion(scene: synth.Scene,
                                                           first_frame: tuple[np.ndarray, np.ndarray]) -> None:
    diffs = []
    for step in (0.00025, 0.0005):
        pose = np.eye(4)
        pose[:3, 3] = [step, 0.6 * step, 0.3 * step]
        diffs.append(np.mean(np.abs(synth.render_image(scene, pose, CAM) - first_frame[0])))
    assert 0.0 < diffs[0] < 1.0  # a 0.3 mm step moves the image by under a tenth of a pixel
    assert 1.8 < diffs[1] / diffs[0] < 2.2, diffs  # linear in the motion: no aliasing steps


def test_render_accepts_a_pose_object_with_matrix_method(scene: synth.Scene) -> None:
    class Pose:
        def __init__(self, m: np.ndarray) -> None:
            self.m = m

        def matrix(self) -> np.ndarray:
            return self.m

    pose = synth.trajectory("circle", 5)[4]
    camera = synth.default_camera(160, 128)
    a = synth.render(scene, pose, camera)
    b = synth.render(scene, Pose(pose), camera)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


# median |residual| measured 0.302, 0.310, 0.288, 0.318 grey levels on 2026-12-17 (AMD EPYC,
# PoCL 3.0): bounds 1.4x
@pytest.mark.parametrize("motion,frame,median_max", [("xyz", 1, 0.42), ("circle", 3, 0.43),
                                                     ("forward", 2, 0.40), ("rotate", 2, 0.45)])
def test_warp_with_true_depth_and_pose_is_photometrically_consistent(scene: synth.Scene, motion: str,
                                                                     frame: int,
                                                                     median_max: float) -> None:
    poses = synth.trajectory(motion, frame + 1)
    i0, d0 = synth.render(scene, poses[0], CAM)
    i1, d1 = synth.render(scene, poses[frame], CAM)
    i0, i1 = np.rint(i0), np.rint(i1)  # as stored by a camera
    h, w = d0.shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = np.stack([(x - CAM.cx) / CAM.fx * d0, (y - CAM.cy) / CAM.fy * d0, d0], -1).reshape(-1, 3)
    rel = np.linalg.inv(poses[frame]) @ poses[0]
    q = pts @ rel[:3, :3].T + rel[:3, 3]
    u = CAM.fx * q[:, 0] / q[:, 2] + CAM.cx
    v = CAM.fy * q[:, 1] / q[:, 2] + CAM.cy
    kernel = np.ones((5, 5), np.uint8)
    near_edge = (cv2.dilate(d0, kernel) / cv2.erode(d0, kernel) > 1.02).ravel()
    ok = (q[:, 2] > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1) & ~near_edge
    visible = np.abs(_bilinear(d1, u[ok], v[ok]) / q[ok, 2] - 1.0) < 0.01
    assert ok.mean() > 0.7 and visible.mean() > 0.98
    residual = _bilinear(i1, u[ok], v[ok])[visible] - i0.ravel()[ok][visible]
    assert np.median(np.abs(residual)) < median_max


# ------------------------------------------------------------------------------------------
# Trajectories and rotations
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("motion", synth.MOTIONS)
def test_trajectory_starts_at_identity(motion: str) -> None:
    assert np.array_equal(synth.trajectory(motion, 3, seed=5)[0], np.eye(4))


#: the motions promised to move < 1.5 cm and < 1 degree per frame at 30 fps (all but fast-rotate)
GENTLE_MOTIONS = tuple(m for m in synth.MOTIONS if m != "fast-rotate")


@pytest.mark.parametrize("motion", GENTLE_MOTIONS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trajectory_moves_less_than_15mm_and_1deg_per_frame(motion: str, seed: int) -> None:
    poses = synth.trajectory(motion, 150, fps=30.0, seed=seed)
    for a, b in zip(poses, poses[1:]):
        assert np.linalg.norm(b[:3, 3] - a[:3, 3]) < 0.015
        assert _rotation_angle_deg(a[:3, :3].T @ b[:3, :3]) < 1.0


@pytest.mark.parametrize("motion", GENTLE_MOTIONS)
def test_trajectory_is_smooth(motion: str) -> None:
    poses = np.array(synth.trajectory(motion, 150, seed=3))
    accel = poses[2:, :3, :] - 2.0 * poses[1:-1, :3, :] + poses[:-2, :3, :]
    # second differences per frame^2 (metres, and rotation entries): < 1.8 m/s^2 at 30 fps, so no
    # jumps (a jump shows up as large as a whole per-frame step, ~1 cm)
    assert np.abs(accel).max() < 2e-3


@pytest.mark.parametrize("motion", synth.MOTIONS)
def test_trajectory_poses_are_rigid(motion: str) -> None:
    for pose in synth.trajectory(motion, 60, seed=4):
        r = pose[:3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
        assert np.array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])


def test_trajectory_is_deterministic_and_seed_dependent() -> None:
    a = synth.trajectory("xyz", 20, seed=0)
    assert all(np.array_equal(p, q) for p, q in zip(a, synth.trajectory("xyz", 20, seed=0)))
    assert not np.allclose(a[10], synth.trajectory("xyz", 20, seed=1)[10])


def test_xyz_motion_travels_like_tum_fr1_xyz() -> None:
    poses = synth.trajectory("xyz", 46)  # 1.5 s
    steps = [np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(poses, poses[1:])]
    assert 0.25 < sum(steps) < 0.6
    extent = np.ptp([p[:3, 3] for p in poses], axis=0)
    assert np.all(extent > 0.02), extent  # all three axes move
    assert max(_rotation_angle_deg(p[:3, :3]) for p in poses) < 6.0


def test_circle_motion_stays_on_a_horizontal_circle_looking_ahead() -> None:
    poses = synth.trajectory("circle", 120)
    centres = np.array([p[:3, 3] for p in poses])
    assert np.allclose(centres[:, 1], 0.0)
    assert np.allclose(np.linalg.norm(centres - [0.0, 0.0, -0.15], axis=1), 0.15)
    for pose in poses:  # the optical axis passes through the look-at point
        ray = pose[:3, 2]
        to_target = np.array([0.0, 0.0, 2.8]) - pose[:3, 3]
        assert np.linalg.norm(np.cross(ray, to_target / np.linalg.norm(to_target))) < 1e-9


def test_forward_motion_dollies_about_30cm() -> None:
    z = [p[2, 3] for p in synth.trajectory("forward", 90)]
    assert 0.28 < max(z) <= 0.3 + 1e-9


def test_rotate_motion_pans_about_10_degrees_with_little_translation() -> None:
    poses = synth.trajectory("rotate", 120)
    pan = [math.degrees(math.atan2(p[0, 2], p[2, 2])) for p in poses]
    assert 8.5 < max(np.abs(pan)) <= 10.0 + 1e-9
    assert max(np.linalg.norm(p[:3, 3]) for p in poses) < 0.02


def test_static_motion_is_identity_throughout() -> None:
    assert all(np.array_equal(p, np.eye(4)) for p in synth.trajectory("static", 10))


def test_rotation_to_quaternion_round_trips() -> None:
    rng = np.random.default_rng(11)
    vectors = [rng.normal(size=3) * s for s in (1e-9, 0.1, 1.0, 3.0) for _ in range(10)]
    vectors += [np.array([math.pi, 0, 0]), np.array([0, math.pi, 0]), np.array([0, 0, math.pi]),
                np.array([1.0, 1.0, 0.0]) / math.sqrt(2) * math.pi]
    for w in vectors:
        r = synth.rotation_from_vector(w)
        q = synth.rotation_to_quaternion(r)
        assert q[3] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-12
        assert np.allclose(_quaternion_to_matrix(q), r, atol=1e-12), w


def test_rotation_from_vector_is_orthonormal_with_the_given_angle() -> None:
    w = np.array([0.3, -0.2, 0.5])
    r = synth.rotation_from_vector(w)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-14)
    assert math.isclose(math.radians(_rotation_angle_deg(r)), np.linalg.norm(w), rel_tol=1e-9)
    assert np.allclose(r @ w, w)  # the axis is fixed


# ------------------------------------------------------------------------------------------
# Sequence folder
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return synth.render_sequence(tmp_path_factory.mktemp("synth") / "seq", frames=3, motion="circle",
                                 seed=0, width=160, height=128)


def _entries(path: Path) -> list[list[str]]:
    return [line.split() for line in path.read_text().splitlines() if not line.startswith("#")]


def test_sequence_has_tum_files_and_counts(sequence: Path) -> None:
    for name in ("rgb.txt", "depth.txt", "groundtruth.txt", "camera.txt", "README.md"):
        assert (sequence / name).is_file(), name
    assert len(list((sequence / "rgb").glob("*.png"))) == 3
    assert len(list((sequence / "depth").glob("*.png"))) == 3
    assert not [p.name for p in sequence.parent.iterdir() if p.name != "seq"]  # no temporary left


def test_sequence_lists_have_headers_and_six_decimal_stamps(sequence: Path) -> None:
    for name, folder in (("rgb.txt", "rgb"), ("depth.txt", "depth")):
        lines = (sequence / name).read_text().splitlines()
        assert lines[2] == "# timestamp filename" and all(line.startswith("#") for line in lines[:3])
        entries = _entries(sequence / name)
        stamps = [f"{1000000000.0 + i / 30.0:.6f}" for i in range(3)]
        assert entries == [[s, f"{folder}/{s}.png"] for s in stamps]
        assert all((sequence / f).is_file() for _, f in entries)


def test_sequence_images_are_8bit_grey_bgr_of_the_render(sequence: Path, scene: synth.Scene) -> None:
    camera = synth.default_camera(160, 128)
    pose = synth.trajectory("circle", 3)[2]
    image = synth.render_image(scene, pose, camera)
    stamp = _entries(sequence / "rgb.txt")[2][1]
    stored = cv2.imread(str(sequence / stamp), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint8 and stored.shape == (128, 160, 3)
    assert np.array_equal(stored[..., 0], stored[..., 1]) and np.array_equal(stored[..., 0], stored[..., 2])
    assert np.array_equal(stored[..., 0], np.clip(np.rint(image), 0, 255).astype(np.uint8))
    assert np.array_equal(cv2.imread(str(sequence / stamp), cv2.IMREAD_GRAYSCALE), stored[..., 0])


def test_sequence_depth_is_16bit_at_5000_per_metre(sequence: Path, scene: synth.Scene) -> None:
    camera = synth.default_camera(160, 128)
    pose = synth.trajectory("circle", 3)[1]
    depth = synth.render_depth(scene, pose, camera)
    stored = cv2.imread(str(sequence / _entries(sequence / "depth.txt")[1][1]), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint16 and stored.shape == (128, 160)
    assert np.array_equal(stored, np.rint(depth * 5000.0).astype(np.uint16))


def test_sequence_groundtruth_is_the_trajectory(sequence: Path) -> None:
    lines = (sequence / "groundtruth.txt").read_text().splitlines()
    assert lines[2] == "# timestamp tx ty tz qx qy qz qw"
    rows = _entries(sequence / "groundtruth.txt")
    stamps = [r[0] for r in _entries(sequence / "rgb.txt")]
    assert [r[0] for r in rows] == stamps
    for row, pose in zip(rows, synth.trajectory("circle", 3)):
        values = np.array([float(v) for v in row[1:]])
        assert np.allclose(values[:3], pose[:3, 3], atol=1e-9)
        assert np.allclose(_quaternion_to_matrix(values[3:] / np.linalg.norm(values[3:])), pose[:3, :3], atol=1e-8)


def test_sequence_camera_txt_is_lsd_slam_pinhole(sequence: Path) -> None:
    cam = synth.default_camera(160, 128)
    lines = (sequence / "camera.txt").read_text().splitlines()
    first = [float(v) for v in lines[0].split()]
    expected = [cam.fx / 160, cam.fy / 128, (cam.cx + 0.5) / 160, (cam.cy + 0.5) / 128, 0.0]
    assert np.allclose(first, expected, rtol=0, atol=1e-15)
    assert lines[1:] == ["160 128", "none", "160 128"]


def test_default_camera_matches_the_640x480_preset() -> None:
    assert synth.default_camera() == synth.PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)
    assert synth.default_camera(160, 128) == synth.PinholeCamera(160, 128, 131.25, 131.25, 79.5, 63.5)


def test_sequence_readme_names_seed_and_motion(sequence: Path) -> None:
    text = (sequence / "README.md").read_text()
    assert "seed: 0" in text and "motion: circle" in text and "lsdflow" in text


def test_sequence_noise_is_seeded_and_reported_progress(tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    a = synth.render_sequence(tmp_path / "a", frames=2, motion="static", width=160, height=128,
                              noise_sigma=2.0, progress=lambda i, n: calls.append((i, n)))
    b = synth.render_sequence(tmp_path / "b", frames=2, motion="static", width=160, height=128, noise_sigma=2.0)
    names = [r[1] for r in _entries(a / "rgb.txt")]
    ia = [cv2.imread(str(a / n), cv2.IMREAD_GRAYSCALE).astype(int) for n in names]
    ib = [cv2.imread(str(b / n), cv2.IMREAD_GRAYSCALE).astype(int) for n in names]
    assert calls == [(1, 2), (2, 2)]
    assert all(np.array_equal(x, y) for x, y in zip(ia, ib))
    assert not np.array_equal(ia[0], ia[1])  # static camera: only the per-frame noise differs
    assert 1.5 < np.std(ia[0] - ia[1]) / math.sqrt(2) < 2.5


def test_interrupted_sequence_leaves_nothing_behind(tmp_path: Path) -> None:
    def stop(i: int, n: int) -> None:
        if i == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        synth.render_sequence(tmp_path / "seq", frames=3, width=160, height=128, progress=stop)
    assert list(tmp_path.iterdir()) == []


def test_terminated_render_leaves_nothing_behind(tmp_path: Path) -> None:
    """SIGTERM (kill, timeout) while rendering: the temporary folder goes, the handler is back."""
    import os
    import signal

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit):
        synth.render_sequence(tmp_path / "seq", frames=3, width=32, height=32,
                              progress=lambda i, n: os.kill(os.getpid(), signal.SIGTERM))
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is before


def test_sequence_refuses_a_non_empty_folder_unless_overwriting(tmp_path: Path) -> None:
    out = tmp_path / "seq"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        synth.render_sequence(out, frames=1, width=160, height=128)
    assert (out / "keep.txt").is_file()
    synth.render_sequence(out, frames=1, width=160, height=128, overwrite=True)
    assert not (out / "keep.txt").exists() and (out / "rgb.txt").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["seq"]


@pytest.mark.parametrize("kwargs,message", [
    ({"frames": 0}, "frames"),
    ({"frames": 2.5}, "frames"),
    ({"motion": "spin"}, "xyz, circle, forward, rotate, static"),
    ({"width": 100}, "width"),
    ({"height": 120}, "height"),
    ({"noise_sigma": -1.0}, "noise_sigma"),
    ({"fps": 0.0}, "fps"),
    ({"frames": 100_001}, "frames must be an integer from 1 to 100000"),
    ({"frames": True}, "frames"),
    ({"seed": -1}, "seed must be a non-negative integer"),
    ({"width": 8192}, "width must be a multiple of 16 from 16 to 4096"),
    ({"noise_sigma": float("inf")}, "noise_sigma"),
    ({"noise_sigma": "2"}, "noise_sigma"),
    ({"fps": float("nan")}, "fps"),
    ({"exposure_jitter": 1.5}, "exposure_jitter must be a number from 0 to 1"),
    ({"exposure_jitter": float("nan")}, "exposure_jitter"),
    ({"blur": 65}, "blur must be an integer from 1 to 64"),
    ({"blur": 1.5}, "blur"),
])
def test_render_sequence_rejects_bad_arguments(tmp_path: Path, kwargs: dict, message: str) -> None:
    args = {"frames": 1, "width": 160, "height": 128} | kwargs
    with pytest.raises(InputError, match=message):
        synth.render_sequence(tmp_path / "seq", **args)
    assert list(tmp_path.iterdir()) == []


def test_check_render_options_names_the_flag_it_is_given() -> None:
    with pytest.raises(InputError, match=r"^--exposure-jitter must be .* got 7\.0$"):
        synth.check_render_options(exposure_jitter=7.0, names=synth.CLI_FLAGS)
    with pytest.raises(InputError, match=r"^exposure_jitter must be"):
        synth.check_render_options(exposure_jitter=7.0)
    synth.check_render_options()  # the defaults are valid
    assert set(synth.CLI_FLAGS) >= {"frames", "motion", "seed", "width", "height", "noise_sigma",
                                    "fps", "exposure_jitter", "blur"}


@pytest.mark.parametrize("where", ["", ".", "..", "f", "f/below"])
def test_render_sequence_refuses_the_current_folder_and_files(tmp_path: Path, monkeypatch,
                                                              where: str) -> None:
    (tmp_path / "cwd").mkdir()
    (tmp_path / "cwd" / "f").write_text("a file\n")
    monkeypatch.chdir(tmp_path / "cwd")
    with pytest.raises(InputError, match="empty|current folder|not a folder"):
        synth.render_sequence(where, frames=1, width=32, height=32, overwrite=True)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["cwd", "f"]


@pytest.mark.parametrize("motion,frames", [("spin", 3), ("xyz", 0), ("xyz", -2)])
def test_trajectory_rejects_bad_arguments(motion: str, frames: int) -> None:
    with pytest.raises(InputError):
        synth.trajectory(motion, frames)


# ------------------------------------------------------------------------------------------
# Camera effects: exposure jitter, motion blur, fast rotation (issue 10, photometric robustness)
# ------------------------------------------------------------------------------------------
SMALL = {"width": 160, "height": 128}


def _grey_frames(seq: Path) -> list[np.ndarray]:
    return [cv2.imread(str(seq / r[1]), cv2.IMREAD_GRAYSCALE).astype(np.float64) for r in _entries(seq / "rgb.txt")]


def _exposure(seq: Path) -> list[tuple[str, float, float]]:
    return [(r[0], float(r[1]), float(r[2])) for r in _entries(seq / "exposure.txt")]


def _files(seq: Path) -> dict[str, bytes]:
    return {str(p.relative_to(seq)): p.read_bytes() for p in sorted(seq.rglob("*")) if p.is_file()}


def _peak_rate_deg_s(poses: list[np.ndarray], fps: float) -> float:
    return max(_rotation_angle_deg(a[:3, :3].T @ b[:3, :3]) for a, b in zip(poses, poses[1:])) * fps


def test_effects_off_are_byte_identical_to_the_defaults(tmp_path: Path) -> None:
    a = synth.render_sequence(tmp_path / "a", frames=2, motion="xyz", noise_sigma=1.0, **SMALL)
    b = synth.render_sequence(tmp_path / "b", frames=2, motion="xyz", noise_sigma=1.0, exposure_jitter=0.0,
                              blur=1, **SMALL)
    fa, fb = _files(a), _files(b)
    assert "exposure.txt" not in fa and fa.keys() == fb.keys() and all(fa[k] == fb[k] for k in fa)
    assert "exposure" not in fa["README.md"].decode() and "blur" not in fa["README.md"].decode()


def test_exposure_jitter_applies_the_recorded_gain_and_offset(tmp_path: Path) -> None:
    plain = synth.render_sequence(tmp_path / "plain", frames=3, motion="circle", **SMALL)
    lit = synth.render_sequence(tmp_path / "lit", frames=3, motion="circle", exposure_jitter=0.15, **SMALL)
    exposure = _exposure(lit)
    assert [e[0] for e in exposure] == [r[0] for r in _entries(lit / "rgb.txt")]
    gains = np.array([e[1] for e in exposure])
    assert np.ptp(gains) > 0.05 and np.all(np.abs(np.log(gains)) < 5 * 0.15)
    for a, b, (_, gain, offset) in zip(_grey_frames(plain), _grey_frames(lit), exposure):
        expected = gain * a + offset  # a is the rounded render, so allow half a level times the gain
        inside = (expected > 1.0) & (expected < 254.0)
        assert inside.mean() > 0.9
        assert np.abs(b - expected)[inside].max() <= 0.5 * gain + 0.5 + 1e-6
        assert abs(b[inside].mean() - expected[inside].mean()) < 0.1
        assert np.all(b[expected >= 255.5] == 255) and np.all(b[expected <= -0.5] == 0)
    again = synth.render_sequence(tmp_path / "again", frames=1, motion="circle", exposure_jitter=0.15, **SMALL)
    assert _exposure(again)[0] == exposure[0] and "exposure jitter: 0.15" in (lit / "README.md").read_text()


def test_blur_is_the_mean_of_sub_frame_renders_and_smears_along_the_motion(tmp_path: Path,
                                                                           scene: synth.Scene) -> None:
    sharp = synth.render_sequence(tmp_path / "sharp", frames=2, motion="fast-rotate", **SMALL)
    blurred = synth.render_sequence(tmp_path / "blurred", frames=2, motion="fast-rotate", blur=3, **SMALL)
    # frame 1 spans t = 1/90, 2/90, 3/90 s: the poses of the same motion sampled at 90 fps
    camera = synth.default_camera(**SMALL)
    subs = [synth.render_image(scene, pose, camera) for pose in synth.trajectory("fast-rotate", 4, fps=90.0)[1:]]
    reference = np.clip(np.rint(np.mean(subs, axis=0)), 0, 255)
    b1, s1 = _grey_frames(blurred)[1], _grey_frames(sharp)[1]
    assert np.abs(b1 - reference).max() <= 1 and np.mean(b1 != reference) < 0.01
    # yaw moves the image horizontally (~11 px over the frame interval at 160x128): the blur
    # removes horizontal gradient energy much more than vertical
    energy = lambda img, axis: float(np.sum(np.diff(img, axis=axis) ** 2))  # noqa: E731
    ratio_x, ratio_y = energy(b1, 1) / energy(s1, 1), energy(b1, 0) / energy(s1, 0)
    assert ratio_x < 0.6 and ratio_x < 0.75 * ratio_y
    assert [r[1] for r in _entries(blurred / "depth.txt")] == [r[1] for r in _entries(sharp / "depth.txt")]
    assert _files(blurred)["groundtruth.txt"] == _files(sharp)["groundtruth.txt"]
    assert all(_files(blurred)[k] == _files(sharp)[k] for k in _files(sharp) if k.startswith("depth/"))


@pytest.mark.parametrize("fps", [15.0, 30.0])
def test_fast_rotate_sweeps_back_and_forth_at_the_stated_rate(fps: float) -> None:
    for seed in (0, 1):
        poses = synth.trajectory("fast-rotate", int(4 * fps), fps=fps, seed=seed)
        rate = _peak_rate_deg_s(poses, fps)
        assert 0.97 * synth.FAST_ROTATE_RATE_DEG_S < rate <= synth.FAST_ROTATE_RATE_DEG_S + 1e-9
        yaw = np.degrees([math.atan2(p[0, 2], p[2, 2]) for p in poses])
        assert yaw.max() > 35.0 and yaw.min() < -35.0  # back and forth through the start heading
        assert np.abs(np.array(poses)[:, :3, 3]).max() < 0.05  # about a pivot just behind the camera
        m = np.array(poses)[:, :3, :]
        # smooth (no jumps), within what a 90 deg/s sinusoidal sweep needs: measured 3.0e-3 at 30 fps
        assert np.abs(m[2:] - 2.0 * m[1:-1] + m[:-2]).max() < 4e-3 * (30.0 / fps) ** 2


def test_cli_synth_passes_the_effects_to_the_renderer(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from lsdflow import cli

    out = tmp_path / "seq"
    assert cli.main(["synth", str(out), "--frames", "4", "--size", "160x128", "--motion", "fast-rotate",
                     "--exposure-jitter", "0.1", "--blur", "2", "--noise", "1"]) == 0
    direct = synth.render_sequence(tmp_path / "direct", frames=4, motion="fast-rotate", noise_sigma=1.0,
                                   exposure_jitter=0.1, blur=2, **SMALL)
    fo, fd = _files(out), _files(direct)
    assert "exposure.txt" in fo and fo.keys() == fd.keys() and all(fo[k] == fd[k] for k in fo)
    # the ground truth written by the CLI reaches the stated angular rate
    rows = np.array([[float(v) for v in r] for r in _entries(out / "groundtruth.txt")])
    poses = [synth._se3(_quaternion_to_matrix(r[4:8]), r[1:4]) for r in rows]
    rate = _peak_rate_deg_s(poses, 1.0 / np.median(np.diff(rows[:, 0])))
    assert 0.97 * synth.FAST_ROTATE_RATE_DEG_S < rate < synth.FAST_ROTATE_RATE_DEG_S + 0.01


@pytest.mark.parametrize("flag,value", [("--exposure-jitter", "-0.1"), ("--exposure-jitter", "nan"),
                                        ("--blur", "0"), ("--blur", "-3")])
def test_cli_synth_rejects_bad_effect_values(tmp_path: Path, capsys: pytest.CaptureFixture, flag: str,
                                             value: str) -> None:
    """The error names the flag, not the Python parameter (the whole list: tests/badinput)."""
    from lsdflow import cli

    assert cli.main(["synth", str(tmp_path / "seq"), "--frames", "2", "--size", "160x128", flag, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"lsdflow: error: {flag} must be")
    assert list(tmp_path.iterdir()) == []
