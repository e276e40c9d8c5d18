"""Tiny synthetic sequences laid out as each dataset's folder, for the reader tests.

A few 64x48 frames of the project's renderer (``lsdflow.synth``, motion ``xyz``) with their exact
camera-to-world poses, written in the EuRoC, KITTI, TUM monoVO, plain-folder and video layouts.
The frames are rendered once per test session (the renderer's scene is shared).
"""
from __future__ import annotations

import functools
import zipfile
from pathlib import Path

import cv2
import numpy as np

from lsdflow import synth
from lsdflow.camera import Camera, write_calibration
from lsdflow.lie import rot_to_quat

W, H = 64, 48
N = 5
#: EuRoC-like start time (ns) and period (ns, 20 Hz).
EUROC_T0_NS = 1403715273262142976
EUROC_DT_NS = 50_000_000


@functools.lru_cache(maxsize=None)
def synth_frames(n: int = N) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], Camera]:
    """``(grey uint8 images, camera-to-world 4x4 poses, camera)``, read-only arrays."""
    scene = synth._shared_scene(0)
    sc = synth.default_camera(W, H)
    cam = Camera(W, H, sc.fx, sc.fy, sc.cx, sc.cy)
    images, poses = [], []
    for pose in synth.trajectory("xyz", n, 30.0, 0):
        img = np.clip(np.rint(synth.render_image(scene, pose, sc)), 0, 255).astype(np.uint8)
        img.setflags(write=False)
        pose = np.array(pose, dtype=np.float64)
        pose.setflags(write=False)
        images.append(img)
        poses.append(pose)
    return tuple(images), tuple(poses), cam


def tum_line(t: float, T: np.ndarray) -> str:
    q = rot_to_quat(T[:3, :3])
    return f"{t:.9f} " + " ".join(repr(float(v)) for v in (*T[:3, 3], *q))


def kitti_line(T: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in T[:3, :4].reshape(-1))


def rotation(axis, angle: float) -> np.ndarray:
    return synth.rotation_from_vector(np.asarray(axis, float) / np.linalg.norm(axis) * angle)


# a camera-to-body transform like EuRoC's cam0 (camera x along -y of the body, ...), plus an offset
T_BS_EXAMPLE = np.eye(4)
T_BS_EXAMPLE[:3, :3] = rotation([0.3, -0.2, 1.0], 1.6)
T_BS_EXAMPLE[:3, 3] = [-0.0216, -0.0647, 0.0098]


def write_euroc(root: Path, T_BS: np.ndarray = T_BS_EXAMPLE, distortion=(0.0, 0.0, 0.0, 0.0),
                n: int = N) -> Path:
    """A EuRoC folder ``root/mav0/...`` with ground truth of the body (= camera @ T_BS^-1)."""
    images, poses, cam = synth_frames(n)
    cam0 = root / "mav0" / "cam0"
    (cam0 / "data").mkdir(parents=True)
    lines = ["#timestamp [ns],filename"]
    for k, img in enumerate(images):
        ns = EUROC_T0_NS + k * EUROC_DT_NS
        cv2.imwrite(str(cam0 / "data" / f"{ns}.png"), img)
        lines.append(f"{ns},{ns}.png")
    (cam0 / "data.csv").write_text("\n".join(lines) + "\n")
    rows = [", ".join(repr(float(v)) for v in row) for row in T_BS]
    data = ",\n         ".join(rows)  # four numbers a line, as EuRoC writes it
    (cam0 / "sensor.yaml").write_text(
        "%YAML:1.0\n---\n# General sensor definitions.\nsensor_type: camera\n"
        "comment: VI-Sensor cam0 (MT9M034)\n\n# Sensor extrinsics wrt. the body-frame.\n"
        f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{data}]\n\n"
        "# Camera specific definitions.\nrate_hz: 20\n"
        f"resolution: [{W}, {H}]\ncamera_model: pinhole\n"
        f"intrinsics: [{cam.fx!r}, {cam.fy!r}, {cam.cx!r}, {cam.cy!r}] #fu, fv, cu, cv\n"
        "distortion_model: radial-tangential\n"
        f"distortion_coefficients: [{', '.join(repr(float(d)) for d in distortion)}]\n"
    )
    gt = root / "mav0" / "state_groundtruth_estimate0"
    gt.mkdir(parents=True)
    rows = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
            "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
            "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
            "b_a_RS_S_z [m s^-2]"]
    for k, T_wc in enumerate(poses):
        T_wb = T_wc @ np.linalg.inv(T_BS)
        x, y, z, w = rot_to_quat(T_wb[:3, :3])
        ns = EUROC_T0_NS + k * EUROC_DT_NS + 1_000_000  # 1 ms after the image, as a real clock
        vals = [*T_wb[:3, 3], w, x, y, z] + [0.0] * 9
        rows.append(f"{ns}," + ",".join(repr(float(v)) for v in vals))
    (gt / "data.csv").write_text("\n".join(rows) + "\n")
    return root


def write_kitti(root: Path, folder: str = "image_0", n: int = N, dt: float = 0.103) -> tuple[Path, Path]:
    """A KITTI sequence ``root/sequences/00`` and its pose file ``root/poses/00.txt``."""
    images, poses, cam = synth_frames(n)
    seq = root / "sequences" / "00"
    (seq / folder).mkdir(parents=True)
    for k, img in enumerate(images):
        out = img if folder == "image_0" else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        cv2.imwrite(str(seq / folder / f"{k:06d}.png"), out)
    (seq / "times.txt").write_text("".join(f"{k * dt:.6e}\n" for k in range(n)))
    P = np.array([[cam.fx, 0.0, cam.cx, 0.0], [0.0, cam.fy, cam.cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
    P2 = P.copy()
    P2[0, 3] = 46.0
    lines = [f"{k}: " + " ".join(f"{v:.12e}" for v in M.reshape(-1))
             for k, M in (("P0", P), ("P1", P), ("P2", P2), ("P3", P2), ("Tr", np.eye(4)[:3]))]
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    (root / "poses").mkdir()
    pose_file = root / "poses" / "00.txt"
    pose_file.write_text("".join(kitti_line(T) + "\n" for T in poses))
    return seq, pose_file


def write_tum_mono(root: Path, zipped: bool = False, images: list[np.ndarray] | None = None,
                   exposures: bool = True, n: int = N) -> Path:
    """A TUM monoVO folder: images/ (or images.zip), times.txt, camera.txt (pinhole FOV form)."""
    frames, _, cam = synth_frames(n)
    images = list(frames) if images is None else images
    root.mkdir(parents=True)
    names = [f"{k:05d}.png" for k in range(len(images))]
    blobs = [cv2.imencode(".png", img)[1].tobytes() for img in images]
    if zipped:
        with zipfile.ZipFile(root / "images.zip", "w") as z:
            for name, blob in zip(names, blobs):
                z.writestr(name, blob)
    else:
        (root / "images").mkdir()
        for name, blob in zip(names, blobs):
            (root / "images" / name).write_bytes(blob)
    lines = [f"{k:05d} {1341845127.0 + k / 30.0:.6f}" + (f" {10.0 + k:.3f}" if exposures else "")
             for k in range(len(images))]
    (root / "times.txt").write_text("\n".join(lines) + "\n")
    write_calibration(root / "camera.txt", cam)
    return root


def write_folder(root: Path, times: bool = False, n: int = N, names: list[str] | None = None) -> Path:
    """A plain image folder with camera.txt (and times.txt with ``times``)."""
    images, _, cam = synth_frames(n)
    root.mkdir(parents=True)
    names = names or [f"frame{k}.png" for k in range(n)]
    for name, img in zip(names, images):
        cv2.imwrite(str(root / name), img)
    if times:
        (root / "times.txt").write_text("".join(f"{100.0 + 0.25 * k}\n" for k in range(n)))
    write_calibration(root / "camera.txt", cam)
    return root


def write_video(path: Path, fps: float = 10.0, n: int = N, fourcc: str = "MJPG") -> Path:
    """A video of the frames (grey; MJPG .avi by default), camera.txt beside it."""
    images, _, cam = synth_frames(n)
    path.parent.mkdir(parents=True, exist_ok=True)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (W, H), isColor=False)
    assert w.isOpened(), f"OpenCV cannot write {fourcc} {path.suffix} here"
    for img in images:
        w.write(img)
    w.release()
    write_calibration(path.parent / "camera.txt", cam)
    return path
