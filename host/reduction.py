"""What the tracking core (host/tracking/pipeline.py) and the Sim(3) alignment core
(host/sim3/pipeline.py) share: a *reduction pipeline*.

A reduction pipeline streams the keypoints of one keyframe level, in blocks of ``UNROLL`` lanes,
through stage kernels (``dataflow``: one kernel per stage, joined by the emulated channels of a
:class:`~lsdflow.channels.ChannelGraph`) or through one kernel that calls the same stage
functions (``fused``), and ends in a banked accumulator that writes ``nsum`` raw float32 sums per
compute unit plus one flag byte per keypoint. The host adds the compute units' sums in
compute-unit order (float64), so results are deterministic.

Keypoint layout (:class:`BlockedKeypoints`): blocks of ``unroll`` keypoints, structure of arrays
within a block (for example x, y, z, idepth lanes). ``n`` keypoints fill blocks
0 .. ceil(n / U) - 1 in order; compute unit ``c`` takes blocks [c n_blk, (c + 1) n_blk) with
``n_blk = blocks_per_cu(n)``; everything past keypoint n is zero, i.e. idepth == 0 padding that
flows through as invalid lanes.

Kernel arguments are named alike in every stage and in the fused kernel (``n_blk``, ``T``,
``cam``, ``frame``, ...), so a pipeline passes one set of named values and every kernel takes the
ones it has (:meth:`lsdflow.stage.StageLauncher.bind`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Mapping, Sequence

import numpy as np
import pyopencl as cl

from .channels import HOST, Channel, ChannelGraph, Fifos
from .opencl import Runtime
from .params import ParamTable
from .stage import StageLauncher

#: (channel, producer, consumer, element struct, hardware depth): one row of a pipeline's graph
ChannelRow = tuple[str, str, str, str, int]


# --- layout ---------------------------------------------------------------------------------------
def blocks_per_cu(n: int, compute_units: int, unroll: int) -> int:
    """Blocks of ``unroll`` keypoints per compute unit for ``n`` keypoints (at least 1)."""
    blocks = -(-max(n, 1) // unroll)
    return -(-blocks // compute_units)


def to_block_layout(columns: np.ndarray, n_total: int, unroll: int) -> np.ndarray:
    """(n, F) per-keypoint columns -> flat float32 blocked layout with zero padding."""
    n, nf = columns.shape
    lanes = np.zeros((n_total, nf), np.float32)
    lanes[:n] = columns
    return np.ascontiguousarray(lanes.reshape(-1, unroll, nf).transpose(0, 2, 1)).reshape(-1)


def from_block_layout(flat: np.ndarray, n_fields: int, unroll: int) -> np.ndarray:
    """Inverse of :func:`to_block_layout`: flat blocked layout -> (n_slots, F) columns."""
    return np.ascontiguousarray(flat.reshape(-1, n_fields, unroll).transpose(0, 2, 1)
                                ).reshape(-1, n_fields)


@dataclass
class BlockedKeypoints:
    """The keypoints of one keyframe level on the device, in the blocked layout (module
    docstring); subclasses add their buffers as fields."""

    level: int
    n: int
    n_blk: int
    compute_units: int
    unroll: int

    @property
    def n_slots(self) -> int:
        """Keypoint slots including padding: CU * n_blk * unroll."""
        return self.compute_units * self.n_blk * self.unroll

    @staticmethod
    def blocked_buffers(context: cl.Context, columns: Sequence[tuple[np.ndarray, int]],
                        compute_units: int, unroll: int) -> tuple[int, int, list[cl.Buffer]]:
        """(n, n_blk, read-only buffers) for per-keypoint arrays given as (array, fields) pairs,
        every array with the same number n of rows."""
        n = len(columns[0][0])
        n_blk = blocks_per_cu(n, compute_units, unroll)
        total = compute_units * n_blk * unroll
        mf = cl.mem_flags
        bufs = [cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                          hostbuf=to_block_layout(np.asarray(a, np.float32).reshape(-1, nf),
                                                  total, unroll))
                for a, nf in columns]
        return n, n_blk, bufs


# --- channel elements -----------------------------------------------------------------------------
class ElementTypes:
    """NumPy mirrors of a pipeline's channel elements, from ``{struct: [(field, type), ...]}``.

    Channel elements are blocks of ``unroll`` keypoints (one per vector lane, structure of
    vectors); ``point[name]`` is the struct with one lane (what the references use).
    """

    def __init__(self, fields: Mapping[str, Sequence[tuple[str, str]]]):
        self.fields = dict(fields)
        self.point = {name: np.dtype(list(f)) for name, f in self.fields.items()}
        self._blocks: dict[int, dict[str, np.dtype]] = {}

    def block_dtypes(self, unroll: int) -> dict[str, np.dtype]:
        """The element dtypes for ``unroll`` lanes: every field becomes an (unroll,) array."""
        if unroll not in self._blocks:
            self._blocks[unroll] = dict(self.point) if unroll == 1 else {
                name: np.dtype([(f, t, (unroll,)) for f, t in fields])
                for name, fields in self.fields.items()}
        return self._blocks[unroll]

    def to_blocks(self, points: np.ndarray, name: str, unroll: int) -> np.ndarray:
        """Per-point structured array of element ``name`` -> blocks of ``unroll`` (zero padded)."""
        bdt = self.block_dtypes(unroll)[name]
        nblk = -(-len(points) // unroll)
        out = np.zeros(nblk, bdt)
        for f in points.dtype.names:
            lanes = np.zeros(nblk * unroll, points.dtype[f])
            lanes[:len(points)] = points[f]
            out[f] = lanes.reshape(nblk, unroll) if unroll > 1 else lanes
        return out

    def from_blocks(self, blocks: np.ndarray, name: str, unroll: int) -> np.ndarray:
        """Blocks of ``unroll`` lanes -> per-point structured array (all lanes, padding
        included)."""
        pdt = self.point[name]
        out = np.zeros(len(blocks) * unroll, pdt)
        for f in pdt.names:
            out[f] = np.asarray(blocks[f]).reshape(-1)
        return out


# --- graph ----------------------------------------------------------------------------------------
def channel_graph(name: str, rows: Sequence[ChannelRow], dtypes: Mapping[str, np.dtype],
                  compute_units: int) -> ChannelGraph:
    """A pipeline's graph from its channel rows; ``dtypes`` maps element structs to dtypes."""
    return ChannelGraph(name, [Channel(n, p, c, dtypes[e], d) for n, p, c, e, d in rows],
                        compute_units)


def host_stage_graph(graph: ChannelGraph, stage: str) -> ChannelGraph:
    """``graph`` with the host standing in for every neighbour of ``stage``.

    Per-stage tests use it to feed one stage kernel and drain its outputs directly.
    """
    chans = []
    for c in graph.channels.values():
        if stage in (c.producer, c.consumer):
            chans.append(Channel(c.name, c.producer if c.producer == stage else HOST,
                                 c.consumer if c.consumer == stage else HOST, c.dtype, c.depth))
    return ChannelGraph(f"{graph.name}[{stage}]", chans, graph.compute_units)


# --- sums -----------------------------------------------------------------------------------------
def triu(dim: int) -> list[tuple[int, int]]:
    """Indices of the upper triangle of a dim x dim matrix, row-major: the order in which the
    accumulators sum A."""
    return [(i, j) for i in range(dim) for j in range(i, dim)]


def sums_to_system(sums: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Unpack the raw sums (upper triangle of A row-major, then g) into (A_sum dim x dim
    symmetric, g_sum dim)."""
    A = np.zeros((dim, dim))
    pairs = triu(dim)
    for k, (i, j) in enumerate(pairs):
        A[i, j] = A[j, i] = sums[k]
    return A, np.asarray(sums[len(pairs):len(pairs) + dim], np.float64).copy()


class UsageMixin:
    """``usage`` of a result with ``usage_sum`` and ``n_ref`` fields."""

    usage_sum: float
    n_ref: int

    @property
    def usage(self) -> float:
        """pointUsage: sum over in-bounds points of min(1, z/z') divided by ALL reference points."""
        return self.usage_sum / self.n_ref if self.n_ref else 0.0


# --- the pipeline ---------------------------------------------------------------------------------
class ReductionPipeline:
    """Build once, then run many passes. A subclass names its table, parameter prefix, programs,
    graph, launchers and number of sums, and turns its inputs into named kernel values."""

    #: the parameter table; its ``{prefix}_CU``, ``_UNROLL``, ``_BANKS``, ``_FIXED_POINT`` and
    #: ``_VARIANT`` entries configure the pipeline
    table: ClassVar[ParamTable]
    prefix: ClassVar[str]
    #: kernel folder: the programs are ``{folder}/pipeline.cl`` and ``{folder}/fused.cl``
    folder: ClassVar[str]
    #: raw sums per compute unit
    nsum: ClassVar[int]
    #: the stage launchers of the dataflow variant, in enqueue order, and the fused one
    launchers: ClassVar[tuple[type[StageLauncher], ...]]
    fused_launcher: ClassVar[type[StageLauncher]]
    #: the channel rows of ``{folder}/channels.h`` and the element dtypes they name
    channels: ClassVar[Sequence[ChannelRow]]
    types: ClassVar[ElementTypes]

    def __init__(self, runtime: Runtime, params: Mapping[str, Any] | None = None):
        self.rt = runtime
        self.params = self.table.resolve(params or {})
        p = self.prefix
        self.compute_units = int(self.params[f"{p}_CU"])
        self.unroll = int(self.params[f"{p}_UNROLL"])
        self.banks = int(self.params[f"{p}_BANKS"])
        self.fixed_point = bool(self.params[f"{p}_FIXED_POINT"])
        self.variant = str(self.params[f"{p}_VARIANT"])
        defines = self.table.defines(self.params)
        if self.variant == "dataflow":
            self.program = runtime.program(f"{self.folder}/pipeline.cl", defines)
            self.graph = self.channel_graph(self.compute_units, self.unroll)
        else:
            self.program = runtime.program(f"{self.folder}/fused.cl", defines)
            self.graph = None
        self.fifos: Fifos | None = None
        self.stages: list[StageLauncher] = []
        self.fused: StageLauncher | None = None
        self._capacity = 0
        self.result_host = np.zeros(self.compute_units * self.nsum, np.float32)
        self.result = cl.Buffer(runtime.context, cl.mem_flags.READ_WRITE, self.result_host.nbytes)
        self.flags: cl.Buffer | None = None
        self._bound: tuple | None = None
        self._last_kps: BlockedKeypoints | None = None

    @classmethod
    def channel_graph(cls, compute_units: int, unroll: int) -> ChannelGraph:
        """The channels of ``{folder}/pipeline.cl``; elements are blocks of ``unroll`` lanes."""
        return channel_graph(cls.folder, cls.channels, cls.types.block_dtypes(unroll),
                             compute_units)

    @classmethod
    def stage_graph(cls, stage: str, compute_units: int, unroll: int) -> ChannelGraph:
        """The pipeline's graph with the host standing in for every neighbour of ``stage``
        (per-stage tests feed one stage kernel and drain its outputs directly)."""
        return host_stage_graph(cls.channel_graph(compute_units, unroll), stage)

    @property
    def frame_dtype(self) -> np.dtype:
        """Pixel type the frame cache expects: uint16 Q8.8 or float32."""
        return np.dtype(np.uint16 if self.fixed_point else np.float32)

    def blocks_per_cu(self, n: int) -> int:
        return blocks_per_cu(n, self.compute_units, self.unroll)

    def _ensure_capacity(self, n_blk: int) -> None:
        if n_blk <= self._capacity:
            return
        cap = max(n_blk, 2 * self._capacity)
        ctx = self.rt.context
        self.flags = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, self.compute_units * cap * self.unroll)
        if self.variant == "dataflow":
            self.fifos = self.graph.allocate(ctx, cap)
            self.stages = [cls(self.program, self.fifos) for cls in self.launchers]
        else:
            self.fused = self.fused_launcher(self.program)
        self._capacity = cap
        self._bound = None

    def _kernels(self) -> list[StageLauncher]:
        return self.stages if self.variant == "dataflow" else [self.fused]

    def _enqueue(self, kps: BlockedKeypoints, key: tuple,
                 bound_values: Callable[[], Mapping[str, Any]],
                 pass_values: Mapping[str, Any]) -> None:
        """Enqueue one pass (no wait). ``bound_values()`` gives the kernel values that stay set
        while ``key`` (the identity of the inputs) is unchanged; ``pass_values`` those of this
        pass. The pipeline adds ``n_blk``, ``result`` and ``flags``."""
        self._ensure_capacity(kps.n_blk)
        if key != self._bound:
            if (kps.compute_units, kps.unroll) != (self.compute_units, self.unroll):
                raise ValueError("keypoints were laid out for another compute-unit/unroll setting")
            values = dict(bound_values(), n_blk=np.uint32(kps.n_blk), result=self.result,
                          flags=self.flags)
            for k in self._kernels():
                k.bind(values)
            self._bound = key
        q = self.rt.queue
        if self.variant == "dataflow":
            self.fifos.reset(q)  # a stage that failed to run must not look healthy
        for k in self._kernels():
            k.bind(pass_values)
            k.enqueue(q, self.compute_units)
        self._last_kps = kps

    def _sums(self) -> np.ndarray:
        """Wait for the pass and return its sums over the compute units (float64, in CU order)."""
        q = self.rt.queue
        if self.variant == "dataflow":
            cl.enqueue_copy(q, self.result_host, self.result, is_blocking=False)
            self.fifos.check(self.fifos.fetch_status(q, blocking=True))
        else:
            cl.enqueue_copy(q, self.result_host, self.result, is_blocking=True)
        per_cu = self.result_host.reshape(self.compute_units, self.nsum)
        return per_cu.astype(np.float64).sum(axis=0)

    def last_flags(self) -> np.ndarray:
        """Per-keypoint flags (the accumulator's bits) of the last evaluation, (n,) uint8."""
        kps = self._last_kps
        if kps is None:
            raise RuntimeError("no evaluation has run yet")
        out = np.empty(kps.n_slots, np.uint8)
        cl.enqueue_copy(self.rt.queue, out, self.flags, is_blocking=True)
        return out[:kps.n].copy()
