"""The keyframe pose graph: one Sim(3) vertex per keyframe, Sim(3) between-edges, optimised with
GTSAM (facts §13; thesis ch. 2-3).

What it holds
-------------
* **Vertices.** One per keyframe: its camera-to-world pose ``T_k`` as a :class:`lsdflow.lie.Sim3`
  (``p_world = T_k.act(p_cam)``). The first keyframe added is the *anchor* (LSD-SLAM's fixed first
  keyframe, §13): after every optimisation the whole solution is moved by one Sim(3) so that the
  anchor sits exactly at its given pose.
* **Edges.** ``(a, b, T_ab, information, kind, residual, usage, huber)`` where the measurement
  ``T_ab = T_a^-1 @ T_b`` maps points of keyframe ``b``'s camera into keyframe ``a``'s camera
  (LSD-SLAM's ``secondToFirst`` with first = a, second = b, §13; the Sim(3) tracker's
  ``S_b->a`` when ``b`` is tracked on ``a``'s reference, §11.4). ``kind`` is ``"parent"`` (from
  tracking / keyframe creation, §11.5) or ``"constraint"`` (from the constraint search / loop
  closure, §11.4). ``information`` is a 7x7 matrix in lsdflow's tangent order (υ, ω, σ).

Conventions, checked by tests/test_posegraph.py
-----------------------------------------------
* **Group elements.** ``gtsam.Similarity3(R, t, s)`` acts as ``p -> s (R p + t)``; lsdflow's
  ``Sim3(R, t, s)`` acts as ``p -> s R p + t``. The same similarity is therefore
  ``Similarity3(R, t / s, s)`` (:func:`sim3_to_gtsam`). Both compose as matrix products (gtsam's
  4x4 ``[[R, t], [0, 1/s]]`` is lsdflow's ``[[sR, t], [0, 1]]`` divided by s), so the map is a
  group homomorphism: ``between``, ``inverse`` and ``*`` agree.
* **Tangent order.** gtsam's Similarity3 tangent is ``[ω(3), υ(3), σ]`` (rotation first, in
  ``Expmap``/``Logmap`` and in every Jacobian); lsdflow's (and Sophus's, facts notation) is
  ``[υ, ω, σ]``. With the homomorphism above the exponentials agree up to this permutation:
  ``sim3_to_gtsam(Sim3.exp(xi)) == Similarity3.Expmap(xi[[3, 4, 5, 0, 1, 2, 6]])``. So a 7x7
  information matrix is permuted, ``Λ_gtsam = P Λ P^T`` (:func:`information_to_gtsam`).
* **Between convention.** gtsam's ``between(a, b) = a^-1 * b``, the same as LSD-SLAM's
  ``secondToFirst = T_first^-1 T_second`` (§13). ``BetweenFactorSimilarity3(a, b, T_ab)`` has the
  error ``e = Logmap(T_ab^-1 * T_a^-1 * T_b)``: the measurement perturbed on the RIGHT,
  ``T_a^-1 T_b = T_ab Exp(e)``.
* **Which side the information lives on.** LSD-SLAM's Sim(3) tracker (§5) optimises the
  reference-to-frame transform with left increments, ``T_rf <- exp(δ) T_rf``, and returns the
  frame-to-reference measurement ``T_fr = T_rf^-1``; its Hessian is therefore the information of
  a RIGHT perturbation of the returned measurement (``T_rf^-1 exp(-δ)``; the sign does not change
  a quadratic form). That is exactly gtsam's error, so the information needs only the
  permutation: ``tangent="right"`` (the default of :meth:`PoseGraph.add_edge`). For an
  information matrix of a LEFT perturbation (``exp(δ) T_ab``) pass ``tangent="left"``: it is
  re-expressed as ``Adj(T_ab)^T Λ Adj(T_ab)`` first. (LSD-SLAM's g2o edge uses the error
  ``log(T_i^-1 T_j M^-1)``, a left perturbation, with the tracker's Hessian unchanged, §11.4 /
  §13; with ``"right"`` this module uses the Hessian where it was measured.)
* **Robust kernel.** Every edge carries a Huber width ``huber`` in Mahalanobis units (g2o and
  gtsam both apply it to sqrt(χ²)): 5·sqrt(6000·loopclosureStrictness) ≈ 474.3 for edges from the
  reciprocal test (§11.4), a fifth of it for the parent fallback edge (§11.5), ``None`` for none.

Solver (why batch Levenberg-Marquardt, not iSAM2)
-------------------------------------------------
LSD-SLAM runs g2o Levenberg-Marquardt on the whole graph in a background thread after new
constraints (§13). :meth:`PoseGraph.optimize` does the same with gtsam's
``LevenbergMarquardtOptimizer``, warm-started from the current estimates, with a fixed (COLAMD)
ordering, so one call is a deterministic function of the graph's contents. A keyframe graph has
tens to a few hundred vertices; a batch solve of that takes milliseconds, while iSAM2's partial
relinearisation makes results depend on the history of updates (and loop closures re-eliminate
most of the tree anyway). Deviation from g2o: gtsam's LM stops on its relative/absolute error
tolerances or ``max_iterations`` instead of LSD-SLAM's 5-iteration chunks with a
``maxChange > 0.02`` test; :class:`OptimizeResult` reports ``max_change`` (LSD-SLAM's measure, the
largest |component| of ``log(T_new T_old^-1)``) so a caller can apply the same schedule.

Background optimisation
-----------------------
:class:`BackgroundOptimizer` runs :meth:`PoseGraph.optimize` when told that new constraints
arrived (:meth:`BackgroundOptimizer.notify`), either synchronously (``deterministic=True``: the
lock-step mode, byte-identical results) or in a thread. The graph has its own lock; an
optimisation works on a snapshot and merges its result back, moving keyframes that were added
meanwhile with their first connected keyframe (as LSD-SLAM's frames follow their parent).

``graph.txt`` (:meth:`PoseGraph.write_graph`)
---------------------------------------------
A ``#`` comment header, then one line per edge in insertion order::

    id_a id_b kind tx ty tz qx qy qz qw scale residual

``id_a id_b`` are keyframe ids, ``kind`` is ``parent`` or ``constraint``, ``t``/``q``/``scale``
are the measurement ``T_ab = T_a^-1 T_b`` (b's camera to a's camera; lsdflow/Sophus translation
``t`` of ``p -> s R p + t``, quaternion x y z w with w >= 0), ``residual`` the alignment's mean
residual (``nan`` when unknown). Numbers use ``%.9g``.
"""
from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping, Optional

import gtsam
import numpy as np

from .io import write_text
from .lie import Sim3, rot_to_quat

KeyframeId = int

#: Edge kinds: from tracking / keyframe creation (§11.5) and from the constraint search (§11.4).
EDGE_KINDS = ("parent", "constraint")

#: loopclosureStrictness (ROS cfg and settings.cpp agree, §0).
LOOPCLOSURE_STRICTNESS = 1.5
#: Huber width of edges from the reciprocal Sim(3) test: 5 sqrt(6000 strictness) ≈ 474.3 (§11.4).
HUBER_CONSTRAINT = 5.0 * math.sqrt(6000.0 * LOOPCLOSURE_STRICTNESS)
#: Huber width of the parent fallback edge: a fifth of the above ≈ 94.87 (§11.5).
HUBER_PARENT_FALLBACK = HUBER_CONSTRAINT / 5.0

#: Index map lsdflow tangent (υ, ω, σ) -> gtsam tangent (ω, υ, σ): ``g = xi[GTSAM_FROM_LSDFLOW]``.
GTSAM_FROM_LSDFLOW = np.array([3, 4, 5, 0, 1, 2, 6])
#: The inverse map: ``xi = g[LSDFLOW_FROM_GTSAM]``.
LSDFLOW_FROM_GTSAM = np.argsort(GTSAM_FROM_LSDFLOW)
#: The permutation matrix P with ``P @ xi == xi[GTSAM_FROM_LSDFLOW]``.
PERMUTATION = np.eye(7)[GTSAM_FROM_LSDFLOW]

#: Default LM iteration limit of one :meth:`PoseGraph.optimize` (g2o's final pass uses 50, §13).
DEFAULT_MAX_ITERATIONS = 50
#: Prior information on the anchor relative to the largest edge information diagonal. Only the
#: linear systems' conditioning depends on it: the graph has a 7-dof gauge freedom and a prior on
#: one vertex is met exactly, and the result is re-anchored exactly afterwards anyway.
_ANCHOR_PRIOR_FACTOR = 1e3


# --------------------------------------------------------------------------------------------
# lsdflow <-> gtsam conversions
# --------------------------------------------------------------------------------------------
def sim3_to_gtsam(T: Sim3) -> gtsam.Similarity3:
    """The same similarity as a ``gtsam.Similarity3`` (gtsam keeps ``t / s``, see module doc)."""
    if not isinstance(T, Sim3):
        raise ValueError(f"expected an lsdflow.lie.Sim3, got {type(T).__name__}")
    return gtsam.Similarity3(gtsam.Rot3(np.array(T.R)), np.array(T.t) / T.s, T.s)


def sim3_from_gtsam(G: gtsam.Similarity3) -> Sim3:
    """The ``lsdflow.lie.Sim3`` of a ``gtsam.Similarity3`` (inverse of :func:`sim3_to_gtsam`)."""
    s = float(G.scale())
    R = np.array(G.rotation().matrix(), dtype=np.float64)
    # gtsam's Rot3 keeps an orthonormal matrix; re-orthonormalise against accumulated rounding.
    U, _, Vt = np.linalg.svd(R)
    return Sim3(U @ Vt, s * np.asarray(G.translation(), dtype=np.float64), s)


def tangent_to_gtsam(xi) -> np.ndarray:
    """lsdflow tangent (υ, ω, σ) -> gtsam tangent (ω, υ, σ)."""
    x = np.asarray(xi, dtype=np.float64)
    if x.shape != (7,):
        raise ValueError(f"a Sim(3) tangent vector has shape (7,), got {x.shape}")
    return x[GTSAM_FROM_LSDFLOW].copy()


def tangent_from_gtsam(g) -> np.ndarray:
    """gtsam tangent (ω, υ, σ) -> lsdflow tangent (υ, ω, σ)."""
    x = np.asarray(g, dtype=np.float64)
    if x.shape != (7,):
        raise ValueError(f"a Sim(3) tangent vector has shape (7,), got {x.shape}")
    return x[LSDFLOW_FROM_GTSAM].copy()


def _check_information(information, name: str = "information") -> np.ndarray:
    H = np.array(information, dtype=np.float64)
    if H.shape != (7, 7):
        raise ValueError(f"{name} must be a 7x7 matrix, got shape {H.shape}")
    if not np.all(np.isfinite(H)):
        raise ValueError(f"{name} must be finite")
    H = 0.5 * (H + H.T)
    eig = np.linalg.eigvalsh(H)
    if not eig[0] > 1e-12 * max(abs(eig[-1]), 1e-300):
        raise ValueError(
            f"{name} must be positive definite (eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g})")
    return H


def information_to_gtsam(information, measurement: Optional[Sim3] = None,
                         tangent: str = "right") -> np.ndarray:
    """A 7x7 information matrix in lsdflow order -> gtsam's order for a BetweenFactor.

    ``tangent="right"``: ``information`` weighs a right perturbation of the measurement,
    ``T_ab exp(δ)`` (what the Sim(3) tracker's Hessian is, see the module doc): only permuted.
    ``tangent="left"``: it weighs ``exp(δ) T_ab``; since ``exp(δ) T = T exp(Adj(T^-1) δ)`` it is
    first re-expressed as ``Adj(T_ab)^T Λ Adj(T_ab)`` (needs ``measurement``).
    """
    H = _check_information(information)
    if tangent == "left":
        if measurement is None:
            raise ValueError("tangent='left' needs the measurement to re-express the information")
        adj = measurement.adjoint()
        H = adj.T @ H @ adj
        H = 0.5 * (H + H.T)
    elif tangent != "right":
        raise ValueError(f"tangent must be 'right' or 'left', got {tangent!r}")
    return PERMUTATION @ H @ PERMUTATION.T


def information_from_gtsam(information_gtsam) -> np.ndarray:
    """gtsam-order 7x7 information -> lsdflow order (inverse of the permutation)."""
    H = np.asarray(information_gtsam, dtype=np.float64)
    return PERMUTATION.T @ H @ PERMUTATION


# --------------------------------------------------------------------------------------------
# The graph
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Edge:
    """One between-edge. ``measurement`` is ``T_a^-1 T_b`` (b's camera into a's camera);
    ``information`` (7x7, lsdflow order, read-only) weighs a right perturbation of it."""

    a: KeyframeId
    b: KeyframeId
    measurement: Sim3
    information: np.ndarray
    kind: str
    residual: float = math.nan
    usage: float = math.nan
    huber: Optional[float] = HUBER_CONSTRAINT
    #: the information in gtsam's order (what the factor uses), read-only
    information_gtsam: np.ndarray = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class OptimizeResult:
    """What one :meth:`PoseGraph.optimize` did."""

    iterations: int
    error_before: float     #: gtsam graph error (0.5 Σ robust χ²) at the start
    error_after: float
    max_change: float       #: max |component| of log(T_new T_old^-1) over keyframes (§13)
    keyframes: int
    edges: int


class PoseGraph:
    """Keyframe Sim(3) pose graph (facts §13). Thread-safe: every method takes the graph's lock;
    :meth:`optimize` solves on a snapshot without holding it."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._poses: dict[KeyframeId, Sim3] = {}
        self._order: list[KeyframeId] = []
        self._edges: list[Edge] = []
        self._adjacency: dict[KeyframeId, set[KeyframeId]] = {}
        self._anchor: Optional[KeyframeId] = None
        self._anchor_pose: Optional[Sim3] = None
        #: incremented by every change; the background optimiser compares it
        self._version = 0

    # ---- building ----------------------------------------------------------------------
    def add_keyframe(self, kf_id: KeyframeId, pose_guess: Sim3) -> None:
        """Add a vertex with its camera-to-world guess. The first one added is the anchor."""
        if not isinstance(pose_guess, Sim3):
            raise ValueError(f"pose_guess must be an lsdflow.lie.Sim3, got "
                             f"{type(pose_guess).__name__}")
        kf_id = _check_id(kf_id)
        with self._lock:
            if kf_id in self._poses:
                raise ValueError(f"keyframe {kf_id} is already in the pose graph")
            self._poses[kf_id] = pose_guess
            self._order.append(kf_id)
            self._adjacency[kf_id] = set()
            if self._anchor is None:
                self._anchor = kf_id
                self._anchor_pose = pose_guess
            self._version += 1

    def set_pose(self, kf_id: KeyframeId, pose: Sim3) -> None:
        """Overwrite a vertex's current estimate (setting the anchor's moves the gauge too)."""
        if not isinstance(pose, Sim3):
            raise ValueError(f"pose must be an lsdflow.lie.Sim3, got {type(pose).__name__}")
        with self._lock:
            self._require(kf_id)
            self._poses[kf_id] = pose
            if kf_id == self._anchor:
                self._anchor_pose = pose
            self._version += 1

    def add_edge(self, a: KeyframeId, b: KeyframeId, T_ab: Sim3, information,
                 kind: str = "constraint", residual: float = math.nan, usage: float = math.nan,
                 huber: Optional[float] = HUBER_CONSTRAINT, tangent: str = "right") -> Edge:
        """Add the edge ``T_ab = T_a^-1 T_b`` (b's camera into a's) with a 7x7 information in
        lsdflow order (see :func:`information_to_gtsam` for ``tangent``); returns it."""
        if kind not in EDGE_KINDS:
            raise ValueError(f"edge kind must be one of {EDGE_KINDS}, got {kind!r}")
        if not isinstance(T_ab, Sim3):
            raise ValueError(f"T_ab must be an lsdflow.lie.Sim3, got {type(T_ab).__name__}")
        if huber is not None and not (math.isfinite(huber) and huber > 0.0):
            raise ValueError(f"huber must be a positive width or None, got {huber!r}")
        a, b = _check_id(a), _check_id(b)
        if a == b:
            raise ValueError(f"an edge needs two different keyframes, got {a} twice")
        H_gtsam = information_to_gtsam(information, T_ab, tangent)
        H = information_from_gtsam(H_gtsam)
        H.flags.writeable = False
        H_gtsam.flags.writeable = False
        edge = Edge(a, b, T_ab, H, kind, float(residual), float(usage),
                    None if huber is None else float(huber), H_gtsam)
        with self._lock:
            self._require(a)
            self._require(b)
            self._edges.append(edge)
            self._adjacency[a].add(b)
            self._adjacency[b].add(a)
            self._version += 1
        return edge

    # ---- queries -----------------------------------------------------------------------
    @property
    def anchor(self) -> Optional[KeyframeId]:
        return self._anchor

    @property
    def version(self) -> int:
        return self._version

    def __contains__(self, kf_id: object) -> bool:
        with self._lock:
            return kf_id in self._poses

    def __len__(self) -> int:
        with self._lock:
            return len(self._order)

    def keyframe_ids(self) -> list[KeyframeId]:
        """Vertex ids in insertion order."""
        with self._lock:
            return list(self._order)

    def pose(self, kf_id: KeyframeId) -> Sim3:
        with self._lock:
            self._require(kf_id)
            return self._poses[kf_id]

    def poses(self) -> dict[KeyframeId, Sim3]:
        """Current camera-to-world estimate of every keyframe, in insertion order."""
        with self._lock:
            return {k: self._poses[k] for k in self._order}

    def edges(self) -> list[Edge]:
        """All edges in insertion order."""
        with self._lock:
            return list(self._edges)

    def neighbours(self, kf_id: KeyframeId) -> set[KeyframeId]:
        """Keyframes joined to ``kf_id`` by at least one edge."""
        with self._lock:
            self._require(kf_id)
            return set(self._adjacency[kf_id])

    def adjacency(self) -> dict[KeyframeId, set[KeyframeId]]:
        """A copy of the neighbour sets of every vertex."""
        with self._lock:
            return {k: set(v) for k, v in self._adjacency.items()}

    def graph_distances(self, source: KeyframeId) -> dict[KeyframeId, int]:
        """Unit-weight graph distance (edge hops) from ``source`` to every reachable keyframe
        (LSD-SLAM's calculateGraphDistancesToFrame, used by §11.3's far test)."""
        with self._lock:
            self._require(source)
            return graph_distances(self._adjacency, source)

    def edge_chi2(self) -> list[float]:
        """Each edge's χ² = e^T Λ e at the current estimates (without the robust kernel)."""
        with self._lock:
            poses = dict(self._poses)
            edges = list(self._edges)
        out = []
        for e in edges:
            g = tangent_to_gtsam(_between_error(poses[e.a], poses[e.b], e.measurement))
            out.append(float(g @ e.information_gtsam @ g))
        return out

    # ---- optimisation ------------------------------------------------------------------
    def optimize(self, max_iterations: int = DEFAULT_MAX_ITERATIONS,
                 relative_error_tol: float = 1e-10, absolute_error_tol: float = 1e-12
                 ) -> OptimizeResult:
        """Levenberg-Marquardt over all keyframe poses from the current estimates (facts §13).

        Works on a snapshot taken under the lock; the result is re-anchored (the anchor keyframe
        exactly at its pose) and merged back. Keyframes added while it ran keep their pose
        relative to their first neighbour that was in the snapshot (or stay put if none).
        """
        if not (isinstance(max_iterations, int) and max_iterations >= 0):
            raise ValueError(f"max_iterations must be an int >= 0, got {max_iterations!r}")
        with self._lock:
            order = list(self._order)
            poses = dict(self._poses)
            edges = list(self._edges)
            anchor, anchor_pose = self._anchor, self._anchor_pose
        if not order:
            return OptimizeResult(0, 0.0, 0.0, 0.0, 0, 0)

        graph = gtsam.NonlinearFactorGraph()
        key = {k: i for i, k in enumerate(order)}
        scale = max([1.0] + [float(np.max(np.diag(e.information_gtsam))) for e in edges])
        graph.add(gtsam.PriorFactorSimilarity3(
            key[anchor], sim3_to_gtsam(anchor_pose),
            gtsam.noiseModel.Gaussian.Information(np.eye(7) * scale * _ANCHOR_PRIOR_FACTOR)))
        for e in edges:
            noise = gtsam.noiseModel.Gaussian.Information(np.array(e.information_gtsam))
            if e.huber is not None:
                noise = gtsam.noiseModel.Robust.Create(
                    gtsam.noiseModel.mEstimator.Huber.Create(e.huber), noise)
            graph.add(gtsam.BetweenFactorSimilarity3(key[e.a], key[e.b],
                                                     sim3_to_gtsam(e.measurement), noise))
        initial = gtsam.Values()
        for k in order:
            initial.insert(key[k], sim3_to_gtsam(poses[k]))

        error_before = float(graph.error(initial))
        iterations = 0
        result = initial
        if edges and max_iterations > 0:
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(max_iterations)
            params.setRelativeErrorTol(relative_error_tol)
            params.setAbsoluteErrorTol(absolute_error_tol)
            params.setOrderingType("COLAMD")
            optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
            result = optimizer.optimize()
            iterations = int(optimizer.iterations())
        error_after = float(graph.error(result))

        optimised = {k: sim3_from_gtsam(result.atSimilarity3(key[k])) for k in order}
        # Exact gauge: move the whole solution so that the anchor is where it was fixed.
        gauge = anchor_pose @ optimised[anchor].inverse()
        optimised = {k: gauge @ T for k, T in optimised.items()}
        optimised[anchor] = anchor_pose
        max_change = max(float(np.max(np.abs((optimised[k] @ poses[k].inverse()).log())))
                         for k in order)

        with self._lock:
            self._merge(optimised, poses)
            self._version += 1
        return OptimizeResult(iterations, error_before, error_after, max_change,
                              len(order), len(edges))

    def _merge(self, optimised: dict[KeyframeId, Sim3], old: dict[KeyframeId, Sim3]) -> None:
        """Write optimised poses back; move vertices added since the snapshot with the first
        snapshot neighbour of theirs (edge insertion order). Caller holds the lock."""
        for k, T in optimised.items():
            self._poses[k] = T
        for k in self._order:
            if k in optimised:
                continue
            for e in self._edges:
                other = e.b if e.a == k else e.a if e.b == k else None
                if other is not None and other in optimised:
                    correction = optimised[other] @ old[other].inverse()
                    self._poses[k] = correction @ self._poses[k]
                    break

    # ---- output ------------------------------------------------------------------------
    def graph_lines(self) -> list[str]:
        """The ``graph.txt`` lines (header first), see the module docstring."""
        lines = ["# lsdflow pose graph: id_a id_b kind tx ty tz qx qy qz qw scale residual",
                 "# measurement T_ab = T_a^-1 T_b (camera b -> camera a), p -> s R p + t"]
        for e in self.edges():
            T = e.measurement
            q = rot_to_quat(T.R)
            nums = [*T.t, *q, T.s, e.residual]
            lines.append(f"{e.a} {e.b} {e.kind} " + " ".join(f"{v:.9g}" for v in nums))
        return lines

    def write_graph(self, path) -> None:
        """Write ``graph.txt`` atomically (temporary name, then rename)."""
        write_text(path, "\n".join(self.graph_lines()) + "\n")

    # ---- internals ---------------------------------------------------------------------
    def _require(self, kf_id: KeyframeId) -> None:
        if kf_id not in self._poses:
            raise KeyError(f"keyframe {kf_id} is not in the pose graph")


def _check_id(kf_id) -> KeyframeId:
    if isinstance(kf_id, bool) or not isinstance(kf_id, (int, np.integer)):
        raise ValueError(f"keyframe ids are ints, got {kf_id!r}")
    return int(kf_id)


def _between_error(T_a: Sim3, T_b: Sim3, T_ab: Sim3) -> np.ndarray:
    """lsdflow-order error of gtsam's BetweenFactor: log(T_ab^-1 T_a^-1 T_b)."""
    return (T_ab.inverse() @ T_a.inverse() @ T_b).log()


def graph_distances(adjacency: Mapping[KeyframeId, Iterable[KeyframeId]],
                    source: KeyframeId) -> dict[KeyframeId, int]:
    """Breadth-first unit-weight distances from ``source`` over an adjacency mapping."""
    dist = {source: 0}
    queue = deque([source])
    while queue:
        k = queue.popleft()
        for n in sorted(adjacency.get(k, ())):
            if n not in dist:
                dist[n] = dist[k] + 1
                queue.append(n)
    return dist


# --------------------------------------------------------------------------------------------
# Background optimisation
# --------------------------------------------------------------------------------------------
class BackgroundOptimizer:
    """Optimises a :class:`PoseGraph` after new constraints (LSD-SLAM's optimisation thread, §13).

    ``deterministic=True`` (lock-step mode): :meth:`notify` optimises synchronously and returns
    the result. ``deterministic=False``: :meth:`start` launches a daemon thread; :meth:`notify`
    wakes it; it optimises whenever the graph's version moved since its last pass (several
    notifications during one pass cost one more pass, not one each). ``on_optimized(result,
    poses)`` is called after every pass (from the optimiser thread in threaded mode).
    :meth:`stop` ends the thread after a final pass if anything is pending.
    """

    def __init__(self, graph: PoseGraph, max_iterations: int = DEFAULT_MAX_ITERATIONS,
                 deterministic: bool = True,
                 on_optimized: Optional[Callable[[OptimizeResult, dict], None]] = None) -> None:
        self.graph = graph
        self.max_iterations = max_iterations
        self.deterministic = deterministic
        self.on_optimized = on_optimized
        self.results: list[OptimizeResult] = []
        self._wake = threading.Condition()
        self._pending = False
        self._stopping = False
        self._busy = False
        self._thread: Optional[threading.Thread] = None
        self._error: Optional[BaseException] = None

    def start(self) -> "BackgroundOptimizer":
        if self.deterministic:
            return self
        if self._thread is not None:
            raise RuntimeError("the background optimiser is already running")
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="lsdflow-posegraph", daemon=True)
        self._thread.start()
        return self

    def notify(self) -> Optional[OptimizeResult]:
        """New vertices/edges are in the graph: optimise (now, or soon in the thread)."""
        if self.deterministic:
            return self._pass()
        with self._wake:
            self._pending = True
            self._wake.notify()
        return None

    def wait_idle(self, timeout: Optional[float] = None) -> bool:
        """Block until no pass is pending or running (threaded mode); re-raises a pass's error."""
        with self._wake:
            ok = self._wake.wait_for(lambda: not (self._pending or self._busy) or
                                     self._error is not None, timeout)
        self._raise()
        return ok

    def stop(self) -> None:
        """Finish pending work and end the thread (no-op in deterministic mode)."""
        if self._thread is None:
            return
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._thread.join()
        self._thread = None
        self._raise()

    def __enter__(self) -> "BackgroundOptimizer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _pass(self) -> OptimizeResult:
        result = self.graph.optimize(self.max_iterations)
        self.results.append(result)
        if self.on_optimized is not None:
            self.on_optimized(result, self.graph.poses())
        return result

    def _run(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._pending or self._stopping)
                if not self._pending and self._stopping:
                    return
                self._pending = False
                self._busy = True
            try:
                self._pass()
            except BaseException as exc:    # surfaced by wait_idle/stop in the caller's thread
                with self._wake:
                    self._error = exc
                    self._busy = False
                    self._wake.notify_all()
                return
            with self._wake:
                self._busy = False
                self._wake.notify_all()

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"pose-graph optimisation failed: {err}") from err
