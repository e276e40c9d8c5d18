"""Running a :class:`lsdflow.system.SlamSystem` over a sequence: lock-step or real time (facts 10).

* Frames are read and undistorted ahead in their own thread (:class:`FrameReader`, a bounded
  queue), in both modes: reading a PNG and undistorting it no longer runs in series with tracking.
  Depth images are decoded there only when the system tracks on them (dataset depth); a
  monocular run decodes its keyframes' alone, on first use (:mod:`lsdflow.datasets.frame`).
  The device pyramid is built by the tracking thread from the reader's uint8 image (building it
  ahead on a queue of the reader's own was measured and not kept: docs/performance.md).
* **Lock-step** (the default of ``lsdflow run`` and of the tests): every frame is tracked, then
  mapped until the mapping queue is empty (LSD-SLAM's dataset runner with hz = 0: tracking waits
  for mapping); the back end (constraint search, optimisation) runs to completion on each finished
  keyframe. Every result is a deterministic function of the input: two runs write byte-identical
  outputs.
* **Real time** (``--realtime``): frames arrive at the sequence's rate (their timestamps; or as
  fast as tracking takes them with ``paced=False``). When tracking is free it takes the NEWEST
  frame that has arrived; frames it never got to are *dropped* (a live camera's frames are not
  queued forever) and keep the last pose, flagged ``dropped`` (and lost) in stats.json. Three
  threads, each with its own OpenCL command queue on the one context: tracking (the caller),
  mapping (:class:`lsdflow.mapper.MappedDepth` with ``threaded=True``: tracked frames are handed
  over, the mapping thread maps the NEWEST queued one and drops the older ones it could not keep
  up with; each update hands the tracker a fresh tracking reference with buffers of its own, so
  tracking never reads a map being rewritten: double-buffered), and the back end (constraint
  search and optimisation, :class:`lsdflow.backend.Backend` with ``threaded=True``), so neither
  mapping nor the graph stalls tracking. A frame taken more than half a frame period late is
  tracked but not handed to mapping. Results depend on timing (not deterministic).
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np


class FrameReader:
    """Reads ``sequence[i]`` for i in ``indices`` in a thread, ``depth`` frames ahead.

    Decoding and undistorting (cv2, which releases the GIL) happen in this thread; so does the
    depth image when ``with_depth`` (the dataset depth source tracks on it): otherwise a frame's
    depth stays undecoded until something reads it (a monocular run: its keyframes, for the
    depth error)."""

    def __init__(self, sequence, indices=None, depth: int = 8, with_depth: bool = False):
        self.sequence = sequence
        self.indices = list(range(len(sequence)) if indices is None else indices)
        self.with_depth = with_depth
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lsdflow-reader", daemon=True)
        self.read_s = 0.0
        self._thread.start()

    def _run(self) -> None:
        try:
            for i in self.indices:
                if self._stop.is_set():
                    return
                t0 = time.perf_counter()
                f = self.sequence[i]
                if self.with_depth:
                    f.depth     # noqa: B018 (decoded here, not in the tracking thread)
                self.read_s += time.perf_counter() - t0
                self._q.put(("frame", f))
        except BaseException as exc:        # re-raised in the consumer's thread
            self._q.put(("error", exc))
            return
        self._q.put(("end", None))

    def __iter__(self):
        while True:
            kind, item = self._q.get()
            if kind == "end":
                return
            if kind == "error":
                raise item
            yield item

    def close(self) -> None:
        self._stop.set()
        while self._thread.is_alive():
            try:
                self._q.get(timeout=0.05)
            except queue.Empty:
                pass


def needs_depth(system) -> bool:
    """Whether ``system`` tracks on the frames' depth images (the dataset depth source), so the
    reader thread decodes them ahead; the mapping depth source needs only its keyframes'."""
    return getattr(getattr(system, "depth_source", None), "name", None) == "dataset"


def reader_for(system, sequence) -> FrameReader:
    """The reader thread of a run of ``system``: frames decoded and undistorted ahead, their depth
    too where the system tracks on it."""
    return FrameReader(sequence, with_depth=needs_depth(system))


@dataclass
class RunTiming:
    """What a run measured (``stats.json`` ``run_timing``)."""

    mode: str
    frames: int = 0
    processed: int = 0
    dropped: int = 0
    wall_s: float = 0.0
    read_s: float = 0.0
    latency_ms: list = field(default_factory=list)

    def as_json(self) -> dict:
        lat = np.asarray(self.latency_ms, np.float64)
        out = {"mode": self.mode, "frames": self.frames, "processed": self.processed,
               "dropped": self.dropped, "wall_s": self.wall_s,
               "reader_busy_s": self.read_s,
               "fps": self.processed / self.wall_s if self.wall_s > 0 else 0.0}
        if lat.size:
            out.update(latency_ms_median=float(np.median(lat)),
                       latency_ms_p99=float(np.percentile(lat, 99)))
        return out


def stop_workers(system) -> None:
    """After a failure mid-run (a bad frame, an interrupt): end the system's worker threads (back
    end, relocaliser, mapping) without their end-of-sequence work, errors of their own ignored.
    A worker left inside OpenCL or OpenCV when the interpreter shuts down aborts the process
    (``terminate called without an active exception``: exit 134 or 139 instead of the error's
    2). Each joins after the item it is on."""
    backend = getattr(system, "backend", None)
    if backend is not None:
        backend.final_retrack = False
    for worker in (backend, getattr(system, "relocaliser", None),
                   getattr(system, "depth_source", None)):
        if worker is None or not hasattr(worker, "close"):
            continue
        try:
            worker.close()
        except Exception:  # noqa: BLE001 (the run's own error is the one to report)
            pass


def run_lockstep(system, sequence, progress=None, observer=None) -> RunTiming:
    """Every frame, in order, tracked then mapped (see the module docstring). ``observer`` (e.g.
    :class:`lsdflow.viewer.RerunViewer`; None: off, no cost) is told ``on_frame(system, frame,
    record)`` after each frame and ``on_close(system)`` after the last optimisation; it only
    reads."""
    timing = RunTiming("lockstep", frames=len(sequence))
    reader = reader_for(system, sequence)
    t0 = time.perf_counter()
    try:
        for n, frame in enumerate(reader, 1):
            t1 = time.perf_counter()
            rec = system.process(frame)
            timing.latency_ms.append((time.perf_counter() - t1) * 1e3)
            timing.processed += 1
            if observer is not None:
                observer.on_frame(system, frame, rec)
            if progress is not None:
                progress(n, rec)
        system.close()
        if observer is not None:
            observer.on_close(system)
    except BaseException:
        stop_workers(system)
        raise
    finally:
        reader.close()
    timing.wall_s = time.perf_counter() - t0
    timing.read_s = reader.read_s
    return timing


def run_realtime(system, sequence, paced: bool = True, progress=None, observer=None) -> RunTiming:
    """Frames at the sequence's rate (``paced``: frame i arrives at its timestamp after the first
    one's) or as fast as tracking takes them; see the module docstring. ``latency_ms``: from a
    frame's arrival to its pose. A frame taken more than half a frame period after its arrival is
    tracked but not mapped. ``observer``: as in :func:`run_lockstep` (in the tracking thread)."""
    timing = RunTiming("realtime" if paced else "realtime-unpaced", frames=len(sequence))
    reader = reader_for(system, sequence)
    it = iter(reader)
    period = 1.0 / 30.0
    if paced and len(sequence) > 1:
        period = max(1e-3, (sequence[len(sequence) - 1].timestamp - sequence[0].timestamp)
                     / (len(sequence) - 1))
    t0 = time.perf_counter()
    first_ts = None
    pending: list = []
    exhausted = False
    try:
        while True:
            if not pending:
                f = next(it, None)
                if f is None:
                    break
                pending.append(f)
            if first_ts is None:
                first_ts = pending[0].timestamp
            if not paced:
                take, pending = pending[0], pending[1:]
                t_in, late = time.perf_counter(), False
            else:
                def arrival(fr):
                    return t0 + (fr.timestamp - first_ts)
                wait = arrival(pending[0]) - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                while not exhausted and arrival(pending[-1]) <= time.perf_counter():
                    f = next(it, None)
                    if f is None:
                        exhausted = True
                    else:
                        pending.append(f)
                now = time.perf_counter()
                arrived = [fr for fr in pending if arrival(fr) <= now]
                pending = pending[len(arrived):]
                if timing.processed == 0:   # the first frame starts the map: never dropped
                    arrived, pending = arrived[:1], arrived[1:] + pending
                take = arrived[-1]
                for fr in arrived[:-1]:     # superseded before tracking was free: dropped
                    system.skip(fr)
                    timing.dropped += 1
                t_in = arrival(take)
                late = now - t_in > 0.5 * period
            rec = system.process(take, map_frame=not late)
            timing.latency_ms.append((time.perf_counter() - t_in) * 1e3)
            timing.processed += 1
            if observer is not None:
                observer.on_frame(system, take, rec)
            if progress is not None:
                progress(timing.processed + timing.dropped, rec)
        system.close()
        if observer is not None:
            observer.on_close(system)
    except BaseException:
        stop_workers(system)
        raise
    finally:
        reader.close()
    timing.wall_s = time.perf_counter() - t0
    timing.read_s = reader.read_s
    return timing
