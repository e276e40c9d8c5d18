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
with it as without it, byte for byte. The hook, in the tracking thread after a frame's tracking
and mapping, takes a snapshot of what changed and logs it; in real-time mode a logging thread of
the viewer's own does the logging (see :class:`RerunViewer`). Its times per frame are in
``stats.json`` (``run.viewer``: ``hook_ms_*``, ``logging_ms_*``, ``logging_cpu_ms_*``).

Entities (rerun entity paths), on the timelines ``frame`` (the input frame index) and ``time``
(the frame's timestamp: a date when it is one, seconds since the epoch after 1973 as in TUM and
EuRoC, else a duration in seconds):

* ``world``: the first camera's frame, right-down-forward (the map's world, in its units);
* ``world/camera``: the current camera, camera-to-world (Transform3D, without the Sim(3) scale),
  its pinhole at ``world/camera/image`` (a frustum) and the current frame there (Image, grey);
* ``world/trajectory``: every frame's camera position so far (one line strip), redrawn from the
  keyframe store whenever the back end moves keyframes;
* ``world/keyframes/<id>``: a finished keyframe's Sim(3) pose (Transform3D: x -> s R x + t;
  logged again whenever the pose graph moves or rescales it) with its frustum (``.../frustum``)
  and its semi-dense points (``.../points``, Points3D, grey): the points of
  :mod:`lsdflow.pointcloud` (the same filter as ``map.ply``) in the keyframe's camera frame, which
  the transform places in world coordinates, exactly where ``map.ply`` has them;
* ``world/graph/constraints``: the accepted constraint (loop-closure) edges of the pose graph,
  segments between keyframe positions;
* ``keyframe/idepth``: the current keyframe's inverse depth as tracking uses it, colour-mapped
  as in LSD-SLAM's depth window (:func:`idepth_colour`: 'turbo' from far, blue, to near, red, on
  0 to twice the keyframe's mean inverse depth) with the keyframe's grey image where there is no
  estimate; logged whenever the map changed (every mapping update);
* ``plots/track_ms``: the tracking time per frame (Scalars).
"""
from __future__ import annotations

import os
import queue
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from .errors import InputError
from .lie import Sim3
from .pointcloud import ABS_DEPTH_VAR_TH, SCALED_DEPTH_VAR_TH, keyframe_points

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


_TURBO: np.ndarray | None = None


def _turbo() -> np.ndarray:
    """matplotlib's 'turbo' colour map as 256 RGBA pixels packed little-endian in uint32 (made
    once)."""
    global _TURBO
    if _TURBO is None:
        from matplotlib import colormaps

        rgba = np.full((256, 4), 255, np.uint8)
        rgba[:, :3] = np.rint(colormaps["turbo"](np.linspace(0.0, 1.0, 256))[:, :3] * 255)
        _TURBO = rgba.view("<u4").ravel()
    return _TURBO


def idepth_colour(idepth: np.ndarray, var: np.ndarray, image: np.ndarray,
                  hi: float) -> np.ndarray:
    """The keyframe's inverse depth as LSD-SLAM's depth window shows it: (h, w, 4) uint8 RGBA
    (opaque), the 'turbo' colour of ρ on [0, hi] (far blue, near red; clipped, 256 steps) where
    there is an estimate (variance > 0), the keyframe's grey value where there is none. (One
    table look-up and one select on packed pixels: about 4 ms at 640x480.)"""
    valid = var > 0
    scale = np.float32(255.0 / hi) if hi > 0 else np.float32(0.0)
    with np.errstate(invalid="ignore"):
        idx = np.clip(np.where(valid, idepth, 0.0).astype(np.float32) * scale + np.float32(0.5),
                      0.0, 255.49).astype(np.uint8)
    grey = grey_u8(image).astype("<u4") * np.uint32(0x010101) | np.uint32(0xFF000000)
    packed = np.where(valid, _turbo()[idx], grey).astype("<u4")
    return packed.view(np.uint8).reshape(*idepth.shape, 4)


def idepth_range(reference) -> float:
    """The top of the colour scale of a keyframe: twice its mean inverse depth (2 in monocular
    mode, where the mean is normalised to 1; 2 × the mean in 1/m when metric)."""
    m = float(getattr(reference, "mean_idepth", 1.0))
    return 2.0 * m if np.isfinite(m) and m > 0 else 2.0


#: The scale above which a keyframe's point set depends on its Sim(3) scale: the map.ply filter's
#: world-unit bound σ² d⁴ s² <= ABS_DEPTH_VAR_TH is implied by σ² d⁴ <= SCALED_DEPTH_VAR_TH
#: while s² <= ABS_DEPTH_VAR_TH / SCALED_DEPTH_VAR_TH (s <= 10).
SCALE_BINDS = float(np.sqrt(ABS_DEPTH_VAR_TH / SCALED_DEPTH_VAR_TH))


def keyframe_cloud(kf, camera) -> tuple[np.ndarray, np.ndarray]:
    """A finished keyframe's semi-dense points in its own camera frame (keyframe units), float32
    (N, 3), and their grey values (N,) uint8: :func:`lsdflow.pointcloud.keyframe_points` (the
    map.ply filter at the keyframe's scale) with the whole Sim(3) pose left to the keyframe's
    Transform3D (:func:`sim3_transform`), so ``kf.pose.act(p)`` are the map.ply points and a pose
    graph optimisation that moves or rescales the keyframe moves them without recomputing."""
    s = kf.pose.s
    pts, grey = keyframe_points(kf.idepth, kf.var, kf.image, camera, Sim3(),
                                abs_var_th=ABS_DEPTH_VAR_TH / (s * s))
    return pts.astype(np.float32), grey


def points_need_refresh(old_scale: float, new_scale: float) -> bool:
    """Whether a keyframe whose scale changed needs its points recomputed (the filter's
    world-unit bound can pass a different set of points), not only its transform logged."""
    return old_scale != new_scale and max(old_scale, new_scale) > SCALE_BINDS


def frame_positions(frames, keyframe_poses: dict) -> list[np.ndarray]:
    """Camera positions of the store's frames (``FramePose`` list) from the keyframe poses
    (id -> Sim3): each frame's world pose is its parent's pose times its pose in the parent
    (:meth:`lsdflow.keyframes.KeyframeStore.world_pose`), whose translation is the parent's
    action on the frame's translation."""
    out = []
    for fp in frames:
        parent = keyframe_poses[fp.parent_id]
        rel = fp.pose_in_parent
        out.append(parent.t if rel is None else parent.act(rel.t))
    return out


def constraint_segments(system) -> np.ndarray:
    """The accepted constraint edges of the pose graph, (M, 2, 3) keyframe positions
    (:func:`lsdflow.backend.loop_edge_curve`, in the map's coordinates)."""
    from .backend import loop_edge_curve

    curve = loop_edge_curve(system, None)
    if curve is None:
        return np.zeros((0, 2, 3))
    return curve.reshape(-1, 3, 3)[:, :2]


# --- the observer ----------------------------------------------------------------------------------
class _Snapshot:
    """What one frame's logging needs, taken in the tracking thread: immutable objects (Sim3
    poses, arrays the system does not write again) and counts, no live system state."""

    __slots__ = ("index", "timestamp", "image", "pose", "track_ms", "frames", "kf_poses",
                 "kf_image", "kf_reference", "keyframes", "segments")

    def __init__(self, **kw):
        for k in self.__slots__:
            setattr(self, k, kw.get(k))


class RerunViewer:
    """Streams a run to rerun (see the module docstring). ``save``: write a recording to this
    path instead of spawning the viewer.

    The hook (:meth:`on_frame`, in the tracking thread) takes a :class:`_Snapshot` of what
    changed (identity checks, a list append); converting and logging it (images, inverse depth,
    point clouds: the costly part) is :meth:`_log`.

    * ``threaded=False`` (lock-step): :meth:`_log` runs in the hook, after the frame's tracking
      and mapping, so tracking itself runs alone, as without the viewer; the frame rate pays
      the logging time. (A logging thread was measured to cost more on a 2-core machine:
      tracking's median per frame doubled, presumably as its many short OpenCL waits re-take
      the GIL behind the logging thread.)
    * ``threaded=True`` (real-time mode, where tracking must not wait): a logging thread of its
      own logs the snapshots; when it falls ``QUEUE_FRAMES`` frames behind, a frame's image and
      camera are skipped (counted: ``frames_skipped``); keyframes, their points and poses never
      are (the next snapshot carries them)."""

    QUEUE_FRAMES = 4

    def __init__(self, camera, *, save: str | os.PathLike | None = None, spawn: bool = False,
                 threaded: bool = False, application_id: str = "lsdflow"):
        rr = require_rerun("--viewer-save" if save is not None else "--viewer")
        self.rr = rr
        self.camera = camera
        self.save = Path(save) if save is not None else None
        self._tmp: Path | None = None
        self.rec = rr.RecordingStream(application_id)
        if self.save is not None:
            self.save.parent.mkdir(parents=True, exist_ok=True)   # checked by check_save_path
            fd, tmp = tempfile.mkstemp(prefix=f".{self.save.name}.", suffix=".tmp",
                                       dir=self.save.parent)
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
        self.frames_skipped = 0
        self.hook_ms: list[float] = []           #: the tracking thread's time in the hook
        self.log_ms: list[float] = []            #: the logging thread's time per snapshot
        self.log_cpu_ms: list[float] = []        #: ... of which it ran on a core (thread_time)
        # tracking-thread state: what the snapshots have handed over so far
        self._kf_pose: dict[int, Sim3] = {}      #: the pose each finished keyframe was handed with
        self._kf_depth: dict[int, np.ndarray] = {}   #: the idepth array its points were made of
        self._store_poses: dict[int, Sim3] = {}  #: every keyframe's pose at the last frame
        self._resync = True                      #: the next snapshot carries every frame's pose
        self._reference = None
        self._positions: list[np.ndarray] = []   #: logging thread: the trajectory so far
        self._edges = -1
        self._pending: list = []                 #: keyframe items of skipped snapshots
        self._static()
        _turbo()    # matplotlib's colour map, loaded here rather than in the first frame's log
        self.threaded = threaded
        self._error: BaseException | None = None
        self._thread = None
        if threaded:
            self._queue: queue.Queue = queue.Queue(maxsize=self.QUEUE_FRAMES)
            self._thread = threading.Thread(target=self._run, name="lsdflow-viewer", daemon=True)
            self._thread.start()

    def _static(self) -> None:
        self.rec.log("world", self.rr.ViewCoordinates.RDF, static=True)
        self.rec.log("world/camera/image", self._pinhole(0.1), static=True)

    def _pinhole(self, plane: float):
        c = self.camera
        return self.rr.Pinhole(focal_length=[c.fx, c.fy], principal_point=[c.cx, c.cy],
                               resolution=[c.width, c.height], camera_xyz=self.rr.ViewCoordinates.RDF,
                               image_plane_distance=plane)

    def _transform(self, pose: Sim3, scaled: bool = False):
        """Camera-to-world as a rerun Transform3D: x -> M x + t with M = R (a camera), or s R (a
        keyframe: its points are in keyframe units)."""
        m = np.asarray(pose.R, np.float64) * (pose.s if scaled else 1.0)
        return self.rr.Transform3D(translation=np.asarray(pose.t, np.float64), mat3x3=m)

    # --- the hook (tracking thread) ----------------------------------------------------------
    def on_frame(self, system, frame, record) -> None:
        """After ``system.process(frame)`` returned ``record``."""
        t0 = time.perf_counter()
        self._raise()
        store = system.store
        keyframes, moved, segments = self._keyframe_changes(system)
        pose = store.world_pose(store.last_frame)
        frames = kf_poses = None
        if moved or self._resync:   # keyframes moved: every frame moved with its parent
            frames, kf_poses = store.frames, dict(self._store_poses)
            self._resync = False
        kf = system.keyframe
        ref = getattr(kf, "reference", None) if kf is not None else None
        new_ref = ref is not None and ref is not self._reference
        if new_ref:
            self._reference = ref
        snap = _Snapshot(index=frame.index, timestamp=frame.timestamp, image=frame.image,
                         pose=pose, track_ms=float(record.track_ms), frames=frames,
                         kf_poses=kf_poses, kf_image=kf.image if new_ref else None,
                         kf_reference=ref if new_ref else None,
                         keyframes=self._pending + keyframes, segments=segments)
        try:
            if self._thread is None:
                self._log_timed(snap)
            else:
                self._queue.put_nowait(snap)
            self._pending = []
        except queue.Full:      # the logging thread is behind: this frame's image is skipped
            self.frames_skipped += 1
            self._pending = snap.keyframes
            self._resync = True             # its trajectory point comes with the next frame
            if new_ref:
                self._reference = None      # hand the keyframe's depth over with the next frame
        self.frames += 1
        self.hook_ms.append((time.perf_counter() - t0) * 1e3)

    def on_close(self, system) -> None:
        """After ``system.close()``: the last keyframe's points and the final optimised poses."""
        t0 = time.perf_counter()
        self._raise()
        keyframes, moved, segments = self._keyframe_changes(system)
        store = system.store
        last = store.last_frame
        snap = _Snapshot(index=last.index if last is not None else 0,
                         timestamp=last.timestamp if last is not None else 0.0,
                         frames=store.frames, kf_poses=dict(self._store_poses),
                         keyframes=self._pending + keyframes, segments=segments)
        self._pending = []
        if self._thread is None:
            self._log_timed(snap)
        else:
            self._queue.put(snap)   # the end: wait for room, nothing is skipped
        self.hook_ms.append((time.perf_counter() - t0) * 1e3)

    def _keyframe_changes(self, system):
        """(finished keyframes whose pose or depth changed since handed over, as (id, pose,
        idepth, var, image, new_depth) items; whether any keyframe of the store moved since the
        last frame; the constraint segments if the graph or a pose changed, else None)."""
        items, moved = [], False
        for kf in system.store:
            old = self._store_poses.get(kf.id)
            moved |= old is not None and old is not kf.pose
            self._store_poses[kf.id] = kf.pose
            if not kf.finished or kf.idepth is None:
                continue
            old = self._kf_pose.get(kf.id)
            new_pose = old is not kf.pose
            new_depth = (self._kf_depth.get(kf.id) is not kf.idepth
                         or (old is not None and points_need_refresh(old.s, kf.pose.s)))
            if new_pose or new_depth:
                self._kf_pose[kf.id] = kf.pose
                self._kf_depth[kf.id] = kf.idepth
                items.append((kf.id, kf.pose, kf.idepth, kf.var, kf.image, new_depth))
        segments = None
        backend = getattr(system, "backend", None)
        if backend is not None:
            n = len(backend.graph.edges())
            if n != self._edges or moved:
                self._edges = n
                segments = constraint_segments(system)
        return items, moved, segments

    # --- the logging thread --------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            snap = self._queue.get()
            try:
                if snap is None:
                    return
                if self._error is None:
                    self._log_timed(snap)
            except BaseException as exc:        # surfaced in the tracking thread
                self._error = exc
            finally:
                self._queue.task_done()

    def _log_timed(self, snap: _Snapshot) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self._log(snap)
        self.log_ms.append((time.perf_counter() - t0) * 1e3)
        self.log_cpu_ms.append((time.thread_time() - c0) * 1e3)

    def _log(self, snap: _Snapshot) -> None:
        rr, log = self.rr, self.rec.log
        self.rec.set_time("frame", sequence=int(snap.index))
        if snap.timestamp > EPOCH_MIN_S:
            self.rec.set_time("time", timestamp=float(snap.timestamp))
        else:
            self.rec.set_time("time", duration=float(snap.timestamp))
        for kf_id, pose, idepth, var, image, new_depth in snap.keyframes:
            path = f"world/keyframes/{kf_id}"
            log(path, self._transform(pose, scaled=True))
            if new_depth:
                kf = _KeyframeData(pose, idepth, var, image)
                pts, grey = keyframe_cloud(kf, self.camera)
                log(path + "/points", rr.Points3D(pts, colors=np.repeat(grey[:, None], 3, axis=1),
                                                  radii=rr.Radius.ui_points(1.5)))
                log(path + "/frustum", self._pinhole(0.05))
        if snap.segments is not None:
            log("world/graph/constraints", rr.LineStrips3D(snap.segments.astype(np.float32),
                                                           colors=[[255, 160, 0]]))
        if snap.frames is not None:
            self._positions = frame_positions(snap.frames, snap.kf_poses)
        elif snap.pose is not None:
            self._positions.append(snap.pose.t)
        log("world/trajectory", rr.LineStrips3D([np.asarray(self._positions, np.float32)]))
        if snap.image is not None:
            log("world/camera", self._transform(snap.pose))
            log("world/camera/image", rr.Image(grey_u8(snap.image)))
            log("plots/track_ms", rr.Scalars(snap.track_ms))
        if snap.kf_reference is not None:
            ref = snap.kf_reference
            log("keyframe/idepth", rr.Image(idepth_colour(ref.idepth0_host, ref.var0_host,
                                                          snap.kf_image, idepth_range(ref)),
                                            color_model="RGBA"))

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"the viewer's logging thread failed: {err}") from err

    # --- the end ---------------------------------------------------------------------------------
    def summary(self) -> dict:
        """The viewer's own time (``stats.json`` ``run.viewer``): in the tracking thread (the
        hook, which includes the logging when not threaded) and logging per frame, wall-clock and
        on a core (``cpu``: the thread's CPU time; the wall-clock time also counts waiting for the
        GIL and the cores)."""
        hook, logged = np.asarray(self.hook_ms, np.float64), np.asarray(self.log_ms, np.float64)
        cpu = np.asarray(self.log_cpu_ms, np.float64)
        out = {"mode": "save" if self.save is not None else "spawn", "threaded": self.threaded,
               "file": str(self.save) if self.save is not None else None,
               "frames": self.frames, "frames_skipped": self.frames_skipped,
               "hook_ms_total": float(hook.sum()), "logging_ms_total": float(logged.sum())}
        if hook.size:
            out.update(hook_ms_median=float(np.median(hook)), hook_ms_max=float(hook.max()))
        if logged.size:
            out.update(logging_ms_median=float(np.median(logged)),
                       logging_ms_max=float(logged.max()), logging_cpu_ms_total=float(cpu.sum()),
                       logging_cpu_ms_median=float(np.median(cpu)))
        return out

    def flush(self) -> None:
        """Wait for the logging thread, send everything logged and end the stream (a saved
        recording is complete, still under its temporary name)."""
        if self._flushed:
            return
        self._flushed = True
        if self._thread is not None and self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self.rec.flush()
        self.rec.disconnect()
        self._raise()

    def close(self, ok: bool = True) -> None:
        """End the stream; a saved recording is moved into place (``ok``) or removed (the run
        failed: its error is the one that counts, not one of the logging thread)."""
        try:
            self.flush()
        except Exception:
            if ok:
                raise
        finally:
            if self._tmp is not None:
                if ok:
                    os.chmod(self._tmp, 0o666 & ~_umask())
                    os.replace(self._tmp, self.save)
                else:
                    self._tmp.unlink(missing_ok=True)
                self._tmp = None


class _KeyframeData:
    """The fields :func:`keyframe_cloud` reads, as handed over in a snapshot."""

    def __init__(self, pose, idepth, var, image):
        self.pose, self.idepth, self.var, self.image = pose, idepth, var, image


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
