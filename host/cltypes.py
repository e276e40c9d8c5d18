"""NumPy mirrors of the kernel-argument structs in kernels/common/types.h, and converters."""
from __future__ import annotations

import numpy as np

LSD_POSE = np.dtype([(n, np.float32) for n in
                     ("r00", "r01", "r02", "t0", "r10", "r11", "r12", "t1", "r20", "r21", "r22", "t2")])
LSD_CAMERA = np.dtype([("fx", np.float32), ("fy", np.float32), ("cx", np.float32), ("cy", np.float32),
                       ("width", np.int32), ("height", np.int32), ("pad0", np.int32), ("pad1", np.int32)])


def pose_arg(R: np.ndarray, t: np.ndarray) -> np.void:
    """An ``lsd_pose`` by-value kernel argument from a rotation and translation."""
    m = np.zeros((3, 4), np.float32)
    m[:, :3] = R
    m[:, 3] = t
    return np.frombuffer(m.tobytes(), LSD_POSE)[0]


def camera_arg(camera) -> np.void:
    """An ``lsd_camera`` argument from anything with width, height, fx, fy, cx, cy."""
    c = np.zeros((), LSD_CAMERA)
    c["fx"], c["fy"], c["cx"], c["cy"] = camera.fx, camera.fy, camera.cx, camera.cy
    c["width"], c["height"] = camera.width, camera.height
    return c[()]
