"""The optional live viewer: what a run makes, streamed to rerun (``lsdflow run ... --viewer``).

``pip install "lsdflow[viewer]"`` brings ``rerun-sdk``. ``--viewer`` spawns the rerun viewer and
streams to it while the run goes on; ``--viewer-save FILE.rrd`` writes the same stream to a
recording without a GUI (headless machines, tests; open it later with ``rerun FILE.rrd``). The
file is written under a temporary name beside FILE and renamed when the run has finished; a run
that fails leaves no file.

It is an *observer*: :func:`lsdflow.threads.run_lockstep` / ``run_realtime`` call
``observer.on_frame(system, frame, record)`` after every processed frame and
``observer.on_close(system)`` after the system's last optimisation; with the viewer off the
observer is None and rerun is never imported (``tests/test_viewer.py`` checks both). The observer
only reads the system (the keyframe store, the current keyframe's tracking reference, the finished
keyframes' depth, the back end's graph): a run writes the same trajectory.txt and keyframes.txt
with it as without it, byte for byte. Its own time per frame is in ``stats.json``
(``run.viewer``); it runs in the tracking thread, after a frame's tracking, so it is not part of
``track_ms`` but of the frame rate end to end.

Entities (rerun entity paths), on the timelines ``frame`` (the input frame index) and ``time``
(the frame's timestamp: a date when it is one, seconds since the epoch after 1973 as in TUM and
EuRoC, else a duration in seconds):

* ``world``: the first camera's frame, right-down-forward (the map's world, in its units);
* ``world/camera``: the current camera, camera-to-world (Transform3D, without the Sim(3) scale),
  its pinhole at ``world/camera/image`` (a frustum) and the current frame there (Image, grey);
* ``world/trajectory``: every frame's camera position so far (one line strip), redrawn from the
  keyframe store whenever the back end moves keyframes;
* ``world/keyframes/<id>``: a finished keyframe's pose (Transform3D: rotation and translation;
  logged again whenever the pose graph moves it) with its frustum (``.../frustum``) and its
  semi-dense points (``.../points``, Points3D, grey): the points of :mod:`lsdflow.pointcloud`
  (the same filter as ``map.ply``) in the keyframe's frame scaled by its Sim(3) scale, so that the
  transform places them in world coordinates, exactly where ``map.ply`` has them;
* ``world/graph/constraints``: the accepted constraint (loop-closure) edges of the pose graph,
  segments between keyframe positions;
* ``keyframe/idepth``: the current keyframe's inverse depth as tracking uses it (DepthImage with
  a colour map: rerun's DepthImage shows the value as "depth", here it is inverse depth in the
  map's units, 1/m when metric), 0 (rerun: no data, not drawn) where there is no estimate; under
  it ``keyframe/image``, the keyframe's grey image, so no-estimate pixels show the grey image as
  in LSD-SLAM's depth window;
* ``plots/track_ms``: the tracking time per frame (Scalars).
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .errors import InputError
from .lie import Sim3
from .pointcloud import keyframe_points

#: The rerun-sdk the viewer is written and tested against (pyproject's ``viewer`` extra).
MIN_RERUN = (0, 46)
INSTALL_HINT = 'pip install "lsdflow[viewer]"'
#: Timestamps above this (1973-03-03) are dates (seconds since the epoch), others durations.
EPOCH_MIN_S = 1e8


def require_rerun(option: str = "--viewer"):
    """The ``rerun`` module, or the one-line error that says how to get it (``option`` names the
    flag that asked for it)."""
    try:
        import rerun
    except ImportError:
        raise InputError(f"{option} needs rerun: {INSTALL_HINT}") from None
    version = getattr(rerun, "__version__", "0")
    try:
        have = tuple(int(v) for v in version.split(".")[:2])
    except ValueError:
        have = MIN_RERUN
    if have < MIN_RERUN:
        raise InputError(f"{option} needs rerun-sdk {'.'.join(map(str, MIN_RERUN))} or newer, found "
                         f"{version}: pip install -U \"lsdflow[viewer]\"")
    return rerun


def check_save_path(path, out_dir=None, option: str = "--viewer-save") -> Path:
    """Where ``--viewer-save`` writes, checked before any work: a file name (not a folder) in a
    folder that can be written, not inside the run's output folder (which is replaced whole)."""
    from .io import check_output_dir

    text = os.fspath(path)
    if not str(text).strip():
        raise InputError(f"{option} is empty; name a recording file, e.g. run.rrd")
    p = Path(text)
    if p.is_dir():
        raise InputError(f"{option} {p} is a folder; name a recording file, e.g. {p / 'run.rrd'}")
    if out_dir is not None and str(out_dir).strip():
        o = Path(os.path.abspath(out_dir))
        if o == Path(os.path.abspath(p)).parent or o in Path(os.path.abspath(p)).parents:
            raise InputError(f"{option} {p} is inside --out {out_dir}, which a run replaces whole; "
                             "save the recording elsewhere")
    check_output_dir(p.parent if str(p.parent) else Path("."), option)
    return p


# --- what is logged, as plain arrays (no rerun needed) -------------------------------------------
def grey_u8(image: np.ndarray) -> np.ndarray:
    """A float grey image (0..255) as uint8, rounded and clipped."""
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def idepth_image(reference) -> np.ndarray:
    """The level-0 inverse depth of a tracking reference, float32, 0 where there is no estimate
    (variance not > 0), which rerun's DepthImage does not draw."""
    d, v = reference.idepth0_host, reference.var0_host
    return np.where(v > 0, d, 0.0).astype(np.float32)


def keyframe_cloud(kf, camera) -> tuple[np.ndarray, np.ndarray]:
    """A finished keyframe's semi-dense points in its own camera frame times its Sim(3) scale,
    float32 (N, 3), and their grey values (N,) uint8: :func:`lsdflow.pointcloud.keyframe_points`
    (the map.ply filter, which needs the scale) with the rotation and translation left to the
    keyframe's Transform3D, so ``kf.pose.R @ p + kf.pose.t`` are the map.ply points."""
    pts, grey = keyframe_points(kf.idepth, kf.var, kf.image, camera, Sim3(None, None, kf.pose.s))
    return pts.astype(np.float32), grey


def constraint_segments(system) -> np.ndarray:
    """The accepted constraint edges of the pose graph, (M, 2, 3) keyframe positions
    (:func:`lsdflow.backend.loop_edge_curve`, in the map's coordinates)."""
    from .backend import loop_edge_curve

    curve = loop_edge_curve(system, None)
    if curve is None:
        return np.zeros((0, 2, 3))
    return curve.reshape(-1, 3, 3)[:, :2]


# --- the observer ----------------------------------------------------------------------------------
class RerunViewer:
    """Streams a run to rerun (see the module docstring). ``save``: write a recording to this
    path instead of spawning the viewer."""

    def __init__(self, camera, *, save: str | os.PathLike | None = None, spawn: bool = False,
                 application_id: str = "lsdflow"):
        rr = require_rerun("--viewer-save" if save is not None else "--viewer")
        self.rr = rr
        self.camera = camera
        self.save = Path(save) if save is not None else None
        self._tmp: Path | None = None
        self.rec = rr.RecordingStream(application_id)
        if self.save is not None:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.save.name}.", suffix=".tmp",
                                       dir=self.save.parent if str(self.save.parent) else ".")
            os.close(fd)
            self._tmp = Path(tmp)
            self.rec.save(self._tmp)
        elif spawn:
            try:
                self.rec.spawn()
            except Exception as exc:    # no viewer binary, no display, ...
                raise InputError(f"--viewer: cannot start the rerun viewer ({exc}); without a "
                                 "display use --viewer-save FILE.rrd") from None
        self._flushed = False
        self.frames = 0
        self.ms: list[float] = []
        self._positions: list[np.ndarray] = []
        self._kf_pose: dict[int, Sim3] = {}      #: the pose each keyframe was last logged with
        self._kf_depth: dict[int, int] = {}      #: id() of the idepth array whose points were logged
        self._reference = None
        self._edges = -1
        self._static()

    def _static(self) -> None:
        rr, c = self.rr, self.camera
        self.rec.log("world", rr.ViewCoordinates.RDF, static=True)
        self.rec.log("world/camera/image", self._pinhole(0.1), static=True)

    def _pinhole(self, plane: float):
        c = self.camera
        return self.rr.Pinhole(focal_length=[c.fx, c.fy], principal_point=[c.cx, c.cy],
                               resolution=[c.width, c.height], camera_xyz=self.rr.ViewCoordinates.RDF,
                               image_plane_distance=plane)

    def _transform(self, pose: Sim3):
        return self.rr.Transform3D(translation=np.asarray(pose.t, np.float64),
                                   mat3x3=np.asarray(pose.R, np.float64))

    def _set_time(self, index: int, timestamp: float) -> None:
        self.rec.set_time("frame", sequence=int(index))
        if timestamp > EPOCH_MIN_S:
            self.rec.set_time("time", timestamp=float(timestamp))
        else:
            self.rec.set_time("time", duration=float(timestamp))

    # --- the hook ----------------------------------------------------------------------------
    def on_frame(self, system, frame, record) -> None:
        """After ``system.process(frame)`` returned ``record``."""
        t0 = time.perf_counter()
        rr, log = self.rr, self.rec.log
        self._set_time(frame.index, frame.timestamp)
        store = system.store
        moved = self._log_keyframes(system)
        pose = store.world_pose(store.last_frame)
        if moved:   # the back end moved keyframes: every frame moved with its parent
            self._positions = [store.world_pose(fp).t for fp in store.frames]
        else:
            self._positions.append(pose.t)
        log("world/camera", self._transform(pose))
        log("world/camera/image", rr.Image(grey_u8(frame.image)))
        log("world/trajectory", rr.LineStrips3D([np.asarray(self._positions, np.float32)]))
        log("plots/track_ms", rr.Scalars(float(record.track_ms)))
        kf = system.keyframe
        ref = getattr(kf, "reference", None) if kf is not None else None
        if ref is not None and ref is not self._reference:   # a new map state since the last frame
            self._reference = ref
            log("keyframe/image", rr.Image(grey_u8(kf.image), draw_order=0.0))
            log("keyframe/idepth", rr.DepthImage(idepth_image(ref), meter=1.0,
                                                 colormap="turbo", draw_order=1.0))
        self.frames += 1
        self.ms.append((time.perf_counter() - t0) * 1e3)

    def on_close(self, system) -> None:
        """After ``system.close()``: the last keyframe's points and the final optimised poses."""
        t0 = time.perf_counter()
        if self.frames:
            if self._log_keyframes(system):
                store = system.store
                self._positions = [store.world_pose(fp).t for fp in store.frames]
                self.rec.log("world/trajectory",
                             self.rr.LineStrips3D([np.asarray(self._positions, np.float32)]))
        self.ms.append((time.perf_counter() - t0) * 1e3)

    def _log_keyframes(self, system) -> bool:
        """Log finished keyframes' points (new or with new depth), every keyframe pose that changed
        and the graph's constraint edges when they changed; True if a logged keyframe moved."""
        rr, log = self.rr, self.rec.log
        moved = False
        for kf in system.store:
            if not kf.finished or kf.idepth is None:
                continue
            path = f"world/keyframes/{kf.id}"
            if self._kf_pose.get(kf.id) is not kf.pose:
                moved |= kf.id in self._kf_pose
                self._kf_pose[kf.id] = kf.pose
                log(path, self._transform(kf.pose))
            if self._kf_depth.get(kf.id) != id(kf.idepth):
                self._kf_depth[kf.id] = id(kf.idepth)
                pts, grey = keyframe_cloud(kf, self.camera)
                log(path + "/points", rr.Points3D(pts, colors=np.repeat(grey[:, None], 3, axis=1),
                                                  radii=rr.Radius.ui_points(1.5)))
                log(path + "/frustum", self._pinhole(0.05 * kf.pose.s))
        backend = getattr(system, "backend", None)
        if backend is not None:
            n = len(backend.graph.edges())
            if n != self._edges or moved:
                self._edges = n
                seg = constraint_segments(system)
                log("world/graph/constraints", rr.LineStrips3D(seg.astype(np.float32),
                                                               colors=[[255, 160, 0]]))
        return moved

    # --- the end ---------------------------------------------------------------------------------
    def summary(self) -> dict:
        """The viewer's own time (``stats.json`` ``run.viewer``)."""
        ms = np.asarray(self.ms, np.float64)
        out = {"mode": "save" if self.save is not None else "spawn",
               "file": str(self.save) if self.save is not None else None,
               "frames_logged": self.frames, "ms_total": float(ms.sum())}
        if ms.size:
            out.update(ms_median=float(np.median(ms)), ms_max=float(ms.max()))
        return out

    def flush(self) -> None:
        """Send everything logged and end the stream (a saved recording is complete, still under
        its temporary name)."""
        if not self._flushed:
            self._flushed = True
            self.rec.flush()
            self.rec.disconnect()

    def close(self, ok: bool = True) -> None:
        """End the stream; a saved recording is moved into place (``ok``) or removed."""
        try:
            self.flush()
        finally:
            if self._tmp is not None:
                if ok:
                    os.chmod(self._tmp, 0o666 & ~_umask())
                    os.replace(self._tmp, self.save)
                else:
                    self._tmp.unlink(missing_ok=True)
                self._tmp = None


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
