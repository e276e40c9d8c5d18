"""The SLAM back end: the keyframe pose graph, constraint search / loop closure and optimisation
(facts 11, 13), fed with every finished keyframe.

:class:`Backend` owns

* a :class:`lsdflow.posegraph.PoseGraph`: one Sim(3) vertex per finished keyframe (its
  camera-to-world pose), the first one the fixed anchor;
* the keyframes' *final* tracking references (:class:`lsdflow.pyramid.TrackingReference` built
  from the finished inverse depth and variance on the keyframe's pyramid, owned buffers: the
  mapping core reuses its own), what the Sim(3) aligner, the close test and the relocaliser
  track against;
* a :class:`lsdflow.constraints.ThumbnailIndex` (appearance candidate for far loops) and a
  :class:`lsdflow.constraints.FailureMemory`.

For each finished keyframe (:meth:`Backend.add_keyframe`) it runs LSD-SLAM's
findConstraintsForNewKeyFrames (:func:`lsdflow.constraints.find_constraints` with forceParent:
the parent edge from the Sim(3) alignment of the keyframe with its tracking parent, facts 11.5,
plus close and far candidates, facts 11.2-11.4) with the real aligner
(:func:`lsdflow.sim3.align.sim3_aligner`; ``fix_scale`` in the depth-source mode, whose poses are
metric), then optimises the whole graph (facts 13). The optimised keyframe poses are handed to
``on_poses(poses)``; the system writes them into the keyframe store, so every frame moves with its
parent keyframe.

``min_index`` (LSD-SLAM: 5, the initialisation phase) excludes the first keyframes as candidates.
Here it defaults to 1: only keyframe 0 is excluded. LSD-SLAM excludes the first five because their
depth still carries the random initialisation; in lsdflow a keyframe is finished only after more
than MIN_NUM_MAPPED updates and its reciprocal Sim(3) test has to pass, and a loop back to the
start of a sequence can only close against the early keyframes (LSD-SLAM measured on the room
loop: 0 constraints). Keyframe 0 itself stays excluded in the monocular mode (its depth started
as noise); with dataset depth (metric, exact from frame 0) ``min_index`` is 0.

Threads (facts 10): three modes.

* ``overlap=True`` (lock-step's default in :func:`lsdflow.system.build_system`): each finished
  keyframe's search and optimisation run in a worker thread with its own OpenCL command queue
  (:func:`fork_runtime`, same context) while tracking and mapping go on; its result is applied at
  a FIXED later point, when the next keyframe is finished (:meth:`Backend.add_keyframe` waits for
  the previous search there, :meth:`Backend.sync`) or at the end. What the tracking thread reads
  (optimised poses, the keyframes' references and views for relocalisation, the graph's
  neighbours) is a snapshot published only at those points (:meth:`Backend._publish`), so runs
  stay deterministic: byte-identical run to run, and the same graph as the serial mode.
* ``overlap=False``, ``threaded=False``: every call runs to completion in the caller's thread.
* ``threaded=True`` (real-time mode): the keyframes queue up for the worker, whose results are
  published as soon as they are ready and picked up with :meth:`Backend.take_poses` between
  frames (the tracking thread never waits for it).

At the end (:meth:`Backend.close`) a final re-tracking pass (LSD-SLAM's idle re-tracking of old
keyframes, facts 11.1, at one deterministic point) re-tests keyframes whose optimised pose moved.
The Sim(3) core runs the tracking core's variant (:func:`sim3_defaults`: ``fused`` on PoCL, 2x
faster than ``dataflow`` per alignment and bit-identical to it).
"""
from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from . import constants as C
from .constraints import (FailureMemory, KeyframeView, SearchResult, ThumbnailIndex,
                          find_constraints)
from .lie import SE3, Sim3, rot_to_quat
from .opencl import Runtime
from .posegraph import PoseGraph, graph_distances
from .pyramid import TrackingReference
from .stats import percentiles
from .tracker import DeviceEvaluator, SE3Tracker, TrackerSettings


def fork_runtime(rt: Runtime) -> Runtime:
    """A Runtime on the same device and context with its own in-order command queue (kernel
    objects, made per runtime by the pipelines, are not shared between threads; the built
    programs are)."""
    r = object.__new__(type(rt))
    r.device_spec, r.prefer = rt.device_spec, rt.prefer
    r.device, r.context = rt.device, rt.context
    r.queue = cl.CommandQueue(rt.context)
    r._programs = rt._programs      # built programs are shared; kernels are made per runtime
    return r


#: Which edges of an accepted reciprocal test enter the graph (Backend.edge_policy).
EDGE_POLICIES = ("best", "both")


def best_direction(edges):
    """Of a test's two edges (the two directions' alignments of one keyframe pair, the same
    images and depths), the one whose 7x7 information has the larger log-determinant: the
    alignment on the reference with more (and better-weighted) points. Ties: the first."""
    def logdet(e):
        sign, val = np.linalg.slogdet(np.asarray(e.information, np.float64))
        return val if sign > 0 else -math.inf
    return max(edges, key=logdet)


def sim3_defaults(tracking_params) -> dict:
    """The Sim(3) core's parameters when none are given: the tracking core's variant (its tuning
    file picks ``fused`` on PoCL's CPU drivers, where the emulated channels of ``dataflow`` are
    traffic in global memory). The two variants are bit-identical (tests/sim3/test_pipeline.py),
    so this changes the search's speed only; lanes, banks and compute units keep the Sim(3)
    table's defaults."""
    variant = (tracking_params or {}).get("TRACK_VARIANT")
    return {} if variant is None else {"SIM3_VARIANT": variant}


def _snapshot(kf):
    """What a worker thread reads of a finished keyframe, copied when it is queued (the
    tracking thread may later re-activate the keyframe and change its depth)."""
    from types import SimpleNamespace

    copy = (lambda a: None if a is None else np.array(a, copy=True))
    return SimpleNamespace(id=kf.id, pose=kf.pose, pyramid=kf.pyramid, image=copy(kf.image),
                           idepth=copy(kf.idepth), var=copy(kf.var), reference=None,
                           reference_is_final=False)


def final_reference(rt: Runtime, kf, compute_units: int, unroll: int) -> TrackingReference:
    """The tracking reference of a finished keyframe from its host inverse depth and variance (NaN
    = none -> -1, invalid) on its own pyramid, with buffers of its own."""
    none = ~np.isfinite(kf.var) | ~np.isfinite(kf.idepth)
    d = np.where(none, -1.0, kf.idepth).astype(np.float32)
    v = np.where(none, -1.0, kf.var).astype(np.float32)
    return TrackingReference(rt, kf.pyramid, d, v, compute_units, unroll)


#: facts 11.1: a keyframe is re-tracked only if its pose moved by at least this (|log| of Sim(3))
#: since its last constraint search.
RETRACK_MIN_MOVE = 0.01

_RETRACK = object()     #: the worker queue's marker for the final re-tracking pass

#: The close test's permaref tracking (facts 4.8): level 4 only, the "TestTrack" LM settings.
PERMAREF_SETTINGS = TrackerSettings(max_its=(0, 0, 0, 0, 5), lambda_initial=0.0, step_size_min=1e-3,
                                    convergence_eps=0.98, min_level=4, max_level=4)


@dataclass
class BackendStats:
    """What the back end did (``stats.json``)."""

    keyframes: int = 0
    edges_tried: int = 0
    edges_accepted: int = 0
    loop_edges: int = 0               #: accepted constraint tests that are not the parent's
    parent_fallbacks: int = 0
    retrack_edges: int = 0            #: loop edges the final re-tracking pass added
    optimizations: int = 0
    search_ms: list = field(default_factory=list)
    optimize_ms: list = field(default_factory=list)
    busy_s: float = 0.0
    searches: list = field(default_factory=list)
    #: per keyframe: the vertex's first pose (tracking's) and its final optimised pose
    keyframe_poses: list = field(default_factory=list)
    #: per graph edge after the final optimisation: ids, kind, measured scale, residual, chi2
    edges: list = field(default_factory=list)

    def as_json(self) -> dict:
        return {"keyframes": self.keyframes, "edges_tried": self.edges_tried,
                "edges_accepted": self.edges_accepted, "loop_edges": self.loop_edges,
                "parent_fallbacks": self.parent_fallbacks,
                "retrack_edges": self.retrack_edges, "optimizations": self.optimizations,
                "constraint_search_ms": percentiles(self.search_ms),
                "optimize_ms": percentiles(self.optimize_ms), "busy_s": self.busy_s,
                "searches": self.searches, "keyframe_poses": self.keyframe_poses,
                "edges": self.edges}


class Backend:
    """See the module docstring."""

    def __init__(self, rt: Runtime, camera, compute_units: int, unroll: int, *,
                 fix_scale: bool = False, min_index: int = 1, threaded: bool = False,
                 appearance: bool = True, close_test: bool = True, tracking=None,
                 tracking_params=None, final_retrack: bool = True, overlap: bool = False,
                 sim3_params=None, edge_policy: str = "best"):
        self.camera = camera
        self.final_retrack = final_retrack
        if edge_policy not in EDGE_POLICIES:
            raise ValueError(f"edge_policy must be one of {EDGE_POLICIES}, got {edge_policy!r}")
        self.edge_policy = edge_policy
        self._closed = False
        self.compute_units, self.unroll = compute_units, unroll
        self.fix_scale = fix_scale
        self.min_index = min_index
        self.threaded = threaded
        #: lock-step with the search overlapped: a worker thread, results applied at fixed points
        self.overlap = bool(overlap) and not threaded
        self._worker = threaded or self.overlap
        self.rt = fork_runtime(rt) if self._worker else rt
        self.graph = PoseGraph()
        # the worker's own state; what the tracking thread reads (references, views, the graph's
        # neighbours) is a snapshot published by _publish
        self._refs: dict[int, TrackingReference] = {}
        self._views: dict[int, KeyframeView] = {}
        self.references: dict[int, TrackingReference] = {}
        self.views: dict[int, KeyframeView] = {}
        self._adjacency: dict[int, set[int]] = {}
        self._worker_poses: dict[int, Sim3] | None = None
        self.parents: dict[int, int | None] = {}
        #: each vertex's pose when it was added (tracking's estimate), for diagnosis
        self.initial_poses: dict[int, Sim3] = {}
        self._searched_at: dict[int, Sim3] = {}   #: pose at the last constraint search
        self.failures = FailureMemory()
        self.index = ThumbnailIndex() if appearance else None
        self.close_test = close_test
        self.stats = BackendStats()
        self._tracking = tracking      #: the tracking pipeline (lock-step: the system's)
        self._tracking_params = tracking_params
        self.sim3_params = sim3_params if sim3_params is not None else sim3_defaults(tracking_params)
        self._lock = threading.Lock()
        self._pending_poses: dict[int, Sim3] | None = None
        self._queue: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        if self._worker:
            self._thread = threading.Thread(target=self._run, name="lsdflow-constraints",
                                            daemon=True)
            self._thread.start()

    # --- the device pieces --------------------------------------------------------------------
    @property
    def tracking(self):
        """A tracking pipeline on the back end's runtime (for the close test's SE(3) tracking)."""
        if self._tracking is None:
            from .tracking.pipeline import TrackingPipeline
            self._tracking = TrackingPipeline(self.rt, self._tracking_params)
        return self._tracking

    def _align(self):
        from .sim3.align import pipeline_for, sim3_aligner
        return sim3_aligner(self.rt, self._refs, pipeline_for(self.rt, self.sim3_params),
                            fix_scale=self.fix_scale)

    def _track_se3(self, ref_id: int, frame_id: int, init: SE3) -> tuple[SE3, bool]:
        """Permaref SE(3) tracking of keyframe ``frame_id``'s image on ``ref_id`` (facts 4.8)."""
        ref = self._refs[ref_id]
        pyr = self._refs[frame_id].pyramid
        out = SE3Tracker(PERMAREF_SETTINGS).track(DeviceEvaluator(self.tracking, ref, pyr), init)
        return out.T, bool(out.good and not out.diverged)

    def _reference(self, kf) -> TrackingReference:
        # with a worker: always a reference of the back end's own runtime (queue)
        if not self._worker and getattr(kf, "reference_is_final", False) and kf.reference is not None:
            return kf.reference
        return final_reference(self.rt, kf, self.compute_units, self.unroll)

    # --- keyframes in ---------------------------------------------------------------------------
    def add_keyframe(self, kf, parent_id: int | None, parent_pose: Sim3 | None = None) -> None:
        """A finished keyframe (pose, idepth, var, image, pyramid) with its tracking parent;
        ``parent_pose``: the parent's pose as the caller knew it when ``kf.pose`` was made (the
        vertex starts at the parent's current estimate times the tracked relative pose)."""
        if self._worker:
            if self.overlap:    # the previous keyframe's search ends here: a fixed point
                self.sync()
            self._raise()
            self._queue.put((_snapshot(kf), parent_id, kf.pose, parent_pose))
        else:
            self._process(kf, parent_id, kf.pose, parent_pose)

    def sync(self) -> None:
        """Lock-step overlap: wait for the queued search to finish and publish its results
        (poses for :meth:`take_poses`, references, views, neighbours). Called at fixed points
        only (a keyframe finished, the end), so the results are deterministic."""
        if self._worker:
            self._queue.join()
        self._raise()
        self._publish()

    def _publish(self) -> None:
        with self._lock:
            if self._worker_poses is not None:
                self._pending_poses = self._worker_poses
                self._worker_poses = None
            self.references = dict(self._refs)
            self.views = dict(self._views)
            self._adjacency = self.graph.adjacency()

    def _done(self) -> None:
        """A job finished: published now, unless lock-step overlap publishes at sync()."""
        if not self.overlap:
            self._publish()

    def _process(self, kf, parent_id: int | None, pose: Sim3, parent_pose: Sim3 | None) -> None:
        try:
            self._search(kf, parent_id, pose, parent_pose)
        finally:
            self._done()

    def _search(self, kf, parent_id: int | None, pose: Sim3, parent_pose: Sim3 | None) -> None:
        t0 = time.perf_counter()
        if kf.id in self._views:     # a re-activated keyframe finished again: new depth only
            self._refs[kf.id] = self._reference(kf)
            self.stats.busy_s += time.perf_counter() - t0
            return
        ref = self._reference(kf)
        self._refs[kf.id] = ref
        self.parents[kf.id] = parent_id
        # the vertex's pose: the parent's current estimate times the tracked relative pose
        if parent_id is not None and parent_id in self.graph and parent_pose is not None:
            pose = self.graph.pose(parent_id) @ (parent_pose.inverse() @ pose)
        view = KeyframeView(kf.id, len(self._views), pose, float(ref.mean_idepth), self.camera,
                            parent_id)
        self.graph.add_keyframe(kf.id, pose)
        self.initial_poses[kf.id] = pose
        self._views[kf.id] = view
        self.stats.keyframes += 1
        if parent_id is None or parent_id not in self._views:
            if self.index is not None and kf.image is not None:
                self.index.add(kf.id, kf.image)
            self.stats.busy_s += time.perf_counter() - t0
            return
        match = None
        if self.index is not None and kf.image is not None:
            # far loops only: keyframes fewer than 4 edges from the parent are close anyway
            skip = {k for k, d in self.graph.graph_distances(parent_id).items() if d < 4}
            skip |= {k for k, v in self._views.items() if v.index < self.min_index}
            best = self.index.best_match(kf.image, exclude=skip | {kf.id})
            match = best[0] if best is not None else None
            self.index.add(kf.id, kf.image)
        self._searched_at[kf.id] = view.cam_to_world
        res: SearchResult = find_constraints(
            view, self._views, self.graph.adjacency(), self._align(),
            track_se3=self._track_se3 if self.close_test else None, appearance_match=match,
            failures=self.failures, force_parent=True, min_index=self.min_index)
        for e in self._edges_of(res):
            e.add_to(self.graph)
        t1 = time.perf_counter()
        self.stats.search_ms.append((t1 - t0) * 1e3)
        self.stats.edges_tried += res.tried
        self.stats.edges_accepted += res.accepted
        loops = [t for t in res.tests if t.accepted and t.b != parent_id]
        self.stats.loop_edges += len(loops)
        self.stats.parent_fallbacks += int(res.parent_fallback)
        self.stats.searches.append({
            "keyframe": kf.id, "parent": parent_id, "candidates": res.candidates,
            "close": res.close, "far": res.far, "appearance_match": match,
            "tests": [{"b": t.b, "accepted": t.accepted, "stage": t.stage,
                       "consistency": t.consistency if math.isfinite(t.consistency) else None}
                      for t in res.tests],
            "parent_fallback": res.parent_fallback, "ms": (t1 - t0) * 1e3})
        self._optimize()
        self.stats.busy_s += time.perf_counter() - t0

    def _edges_of(self, res: SearchResult) -> list:
        """The edges a search adds to the graph: with ``edge_policy == "both"`` both edges of
        every accepted test (LSD-SLAM, facts 11.4); with ``"best"`` one per test, the direction
        whose information has the larger log-determinant (see :func:`best_direction`)."""
        if self.edge_policy == "both":
            return list(res.edges)
        out = []
        for t in res.tests:
            if t.accepted and t.edges:
                out.append(best_direction(t.edges))
        tested = {id(x) for t in res.tests for x in t.edges}
        fallback = [e for e in res.edges if id(e) not in tested]   # the parent fallback edge
        return out + fallback

    def retrack(self) -> int:
        """LSD-SLAM's re-tracking of old keyframes (facts 11.1: forceParent off, no appearance
        match, close threshold 1), run for every keyframe in order of id whose optimised pose has
        moved (|log| >= RETRACK_MIN_MOVE) since its last constraint search, then one optimisation
        if an edge was added. Lock-step runs it at one fixed point (the end of the sequence), so
        results stay deterministic; returns the number of accepted edges."""
        t0 = time.perf_counter()
        added = 0
        for k in sorted(self._views):
            view = self._views[k]
            last = self._searched_at.get(k)
            if last is None or view.parent is None:
                continue
            moved = float(np.linalg.norm((view.cam_to_world @ last.inverse()).log()))
            if moved < RETRACK_MIN_MOVE:
                continue
            res = find_constraints(view, self._views, self.graph.adjacency(), self._align(),
                                   track_se3=self._track_se3 if self.close_test else None,
                                   appearance_match=None, failures=self.failures,
                                   force_parent=False, min_index=self.min_index)
            self._searched_at[k] = view.cam_to_world
            for e in self._edges_of(res):
                e.add_to(self.graph)
            self.stats.edges_tried += res.tried
            self.stats.edges_accepted += res.accepted
            self.stats.loop_edges += res.accepted
            self.stats.retrack_edges += res.accepted
            self.stats.searches.append({
                "keyframe": k, "retrack": True, "candidates": res.candidates, "close": res.close,
                "far": res.far,
                "tests": [{"b": t.b, "accepted": t.accepted, "stage": t.stage,
                           "consistency": t.consistency if math.isfinite(t.consistency) else None}
                          for t in res.tests]})
            added += res.accepted
        if added:
            self._optimize()
        self.stats.busy_s += time.perf_counter() - t0
        self._done()
        return added

    def _optimize(self) -> None:
        t0 = time.perf_counter()
        self.graph.optimize()
        self.stats.optimizations += 1
        self.stats.optimize_ms.append((time.perf_counter() - t0) * 1e3)
        poses = self.graph.poses()
        if self.fix_scale:  # metric mode: the graph's scale freedom is not used (scale 1)
            poses = {k: Sim3(p.R, p.t, 1.0) for k, p in poses.items()}
        for k, p in poses.items():
            v = self._views[k]
            self._views[k] = KeyframeView(v.id, v.index, p, v.mean_idepth, v.camera, v.parent)
        with self._lock:
            self._worker_poses = dict(poses)

    # --- poses out ------------------------------------------------------------------------------
    def take_poses(self) -> dict[int, Sim3] | None:
        """The latest optimised keyframe poses not yet taken (None if none)."""
        self._raise()
        with self._lock:
            p, self._pending_poses = self._pending_poses, None
        return p

    def wait_idle(self) -> None:
        """Block until every queued keyframe has been processed and publish the results."""
        self.sync()

    def close(self) -> None:
        """The end of the sequence: the final re-tracking pass (:meth:`retrack`, if
        ``final_retrack``), then the worker thread ends."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            if self.final_retrack:
                self._queue.put(_RETRACK)
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        elif self.final_retrack and self._error is None:
            self.retrack()
        self._raise()
        self._publish()
        self._final_stats()

    def _final_stats(self) -> None:
        """stats.json's per-keyframe poses (first guess and optimised) and per-edge chi2 at the
        final estimate: what a comparison with ground truth needs (docs/backend.md)."""
        def pose(T: Sim3) -> dict:
            return {"t": [float(v) for v in T.t], "q": [float(v) for v in rot_to_quat(T.R)],
                    "scale": float(T.s)}
        final = self.graph.poses()
        self.stats.keyframe_poses = [{"id": k, "initial": pose(self.initial_poses[k]),
                                      "optimised": pose(final[k])}
                                     for k in final if k in self.initial_poses]
        self.stats.edges = [{"a": e.a, "b": e.b, "kind": e.kind, "scale": float(e.measurement.s),
                             "residual": e.residual if math.isfinite(e.residual) else None,
                             "chi2": c}
                            for e, c in zip(self.graph.edges(), self.graph.edge_chi2())]

    # --- queries (relocalisation) ----------------------------------------------------------------
    def neighbours_first(self, last_id: int | None) -> list[int]:
        """Keyframe ids in the graph ordered by graph distance from ``last_id`` (its neighbours
        first), then the unreachable ones; ties by id, newest first."""
        with self._lock:
            adjacency = self._adjacency
        ids = list(adjacency)
        if last_id is None or last_id not in adjacency:
            return sorted(ids, reverse=True)
        dist = graph_distances(adjacency, last_id)
        return sorted(ids, key=lambda k: (dist.get(k, 10 ** 9), -k))

    # --- the worker thread -------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self._error is None:
                    if item is _RETRACK:
                        self.retrack()
                    else:
                        self._process(*item)
            except BaseException as exc:    # surfaced in the caller's thread
                self._error = exc
            finally:
                self._queue.task_done()

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"the constraint/optimisation thread failed: {err}") from err


# --- outputs --------------------------------------------------------------------------------------
def loop_edge_curve(system, trajectory_eval: dict | None) -> np.ndarray | None:
    """The accepted constraint (loop) edges of ``system``'s graph as one polyline of NaN-separated
    segments between the keyframes' positions, (N, 3), transformed like the plotted estimate
    (with the trajectory evaluation's alignment when there is one); None without such edges."""
    backend = getattr(system, "backend", None)
    if backend is None:
        return None
    edges = {tuple(sorted((e.a, e.b))) for e in backend.graph.edges() if e.kind == "constraint"}
    if not edges:
        return None
    A = None
    if trajectory_eval and "ate_alignment" in trajectory_eval:
        A = np.array(trajectory_eval["ate_alignment"], np.float64)
    pts = []
    for a, b in sorted(edges):
        for k in (a, b):
            p = system.store.keyframe(k).pose.t
            pts.append(A[:3, :3] @ p + A[:3, 3] if A is not None else p)
        pts.append(np.full(3, np.nan))
    return np.array(pts, np.float64)


def backend_summary(system) -> dict:
    """Per-thread busy time, constraint search and optimisation times, edges tried/accepted and
    relocalisations (the ``stats.json`` summary's back-end part)."""
    recs = system.records
    out = {
        "tracking_busy_s": float(sum(r.track_ms + r.pyramid_ms for r in recs)) / 1e3,
        "mapping_busy_s": float(sum(m.ms for m in system.map_records)) / 1e3,
        "relocalisations": len(getattr(system, "relocalisations", [])),
        "reactivations": len(getattr(system, "reactivations", [])),
        "dropped_frames": sum(bool(getattr(r, "dropped", False)) for r in recs),
        "mapped_share": (sum(1 for m in system.map_records if m.kind == "update")
                         / max(1, sum(1 for r in recs if r.evaluations))),
    }
    backend = getattr(system, "backend", None)
    if backend is not None:
        st = backend.stats.as_json()
        out.update(constraint_busy_s=st["busy_s"], edges_tried=st["edges_tried"],
                   edges_accepted=st["edges_accepted"], loop_edges=st["loop_edges"],
                   parent_fallbacks=st["parent_fallbacks"], optimizations=st["optimizations"],
                   constraint_search_ms=st["constraint_search_ms"], optimize_ms=st["optimize_ms"],
                   graph_edges=len(backend.graph.edges()))
        first = min((kf.id for kf in system.store), default=None)
        out["loop_to_first"] = any(e.kind == "constraint" and first in (e.a, e.b)
                                   and abs(e.a - e.b) > 1 for e in backend.graph.edges())
    if len(system.store.frames) > 1:
        _, poses = system.store.trajectory()
        out["start_end_gap"] = float(np.linalg.norm(poses[-1, :3] - poses[0, :3]))
    return out
