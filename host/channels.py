"""The host side of a dataflow pipeline: its channel graph and the emulated FIFOs.

A pipeline declares its channels once (name, producer stage, consumer stage, element dtype,
hardware depth). From that :class:`ChannelGraph`

* checks that each stage launcher names its channels in the order its kernel signature has them
  and that every channel has exactly the producer and consumer it claims;
* allocates, for the emulated backend (``kernels/common/channels.h``), one FIFO buffer per channel
  (``compute_units x capacity`` elements) and ONE status buffer of counters for the whole
  pipeline, and hands each stage the four kernel arguments of each of its channels;
* after a run, reads the counters and raises :class:`~lsdflow.errors.ChannelError` when a producer
  wrote more than the capacity (the kernel dropped the excess instead of corrupting memory), when
  a consumer read more than was written (on hardware: a deadlock), or when elements were left
  unread (on hardware they would poison the next run).

The host itself may stand at either end of a channel (``"host"``): per-stage tests feed a stage
by writing its input FIFO and read its output FIFO, exactly as the neighbouring stages would.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np
import pyopencl as cl

from .errors import ChannelError

HOST = "host"


@dataclass(frozen=True)
class Channel:
    name: str
    producer: str
    consumer: str
    dtype: np.dtype
    depth: int = 64  #: FIFO depth on hardware (the CHANNEL() declaration); emulation sizes by stream

    def __post_init__(self) -> None:
        object.__setattr__(self, "dtype", np.dtype(self.dtype))
        if not self.name.startswith("ch_"):
            raise ValueError(f"channel names start with ch_ (ch_<producer>_to_<consumer>): {self.name}")


class ChannelGraph:
    """The channels of one pipeline, in a fixed order (their status slots follow that order)."""

    def __init__(self, name: str, channels: Sequence[Channel], compute_units: int = 1):
        if compute_units < 1:
            raise ValueError("compute_units must be >= 1")
        names = [c.name for c in channels]
        if len(set(names)) != len(names):
            raise ValueError(f"{name}: duplicate channel names in {names}")
        self.name = name
        self.channels = {c.name: c for c in channels}
        self.order = names
        self.compute_units = compute_units

    def __getitem__(self, name: str) -> Channel:
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f"{self.name}: no channel {name!r} (have {self.order})") from None

    def slot(self, name: str) -> int:
        return self.order.index(name) * 2 * self.compute_units

    def stages(self) -> list[str]:
        seen: list[str] = []
        for c in self.channels.values():
            for s in (c.producer, c.consumer):
                if s != HOST and s not in seen:
                    seen.append(s)
        return seen

    def check_stage(self, stage: str, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        """Raise ValueError unless ``stage`` consumes exactly ``inputs`` and produces ``outputs``."""
        named = list(inputs) + list(outputs)
        unknown = [n for n in named if n not in self.channels]
        if unknown:
            raise ValueError(f"{self.name}: stage {stage} names unknown channels {unknown}"
                             f" (have {self.order})")
        repeated = sorted({n for n in named if named.count(n) > 1})
        if repeated:  # the set comparison below would not see it; the bound arguments would shift
            raise ValueError(f"{self.name}: stage {stage} names {repeated} more than once")
        for n in inputs:
            if self[n].consumer != stage:
                raise ValueError(f"{self.name}: {n} is consumed by {self[n].consumer}, not {stage}")
        for n in outputs:
            if self[n].producer != stage:
                raise ValueError(f"{self.name}: {n} is produced by {self[n].producer}, not {stage}")
        want_in = {c.name for c in self.channels.values() if c.consumer == stage}
        want_out = {c.name for c in self.channels.values() if c.producer == stage}
        if set(inputs) != want_in or set(outputs) != want_out:
            raise ValueError(
                f"{self.name}: stage {stage} declares inputs {list(inputs)} / outputs {list(outputs)}"
                f" but the graph has {sorted(want_in)} / {sorted(want_out)}"
            )

    def allocate(self, context: cl.Context, capacity: int | Mapping[str, int]) -> "Fifos":
        return Fifos(self, context, capacity)


class Fifos:
    """The emulated FIFOs of one pipeline instance (buffers reused across runs)."""

    def __init__(self, graph: ChannelGraph, context: cl.Context, capacity: int | Mapping[str, int]):
        self.graph = graph
        self.context = context
        cu = graph.compute_units
        if isinstance(capacity, Mapping):
            missing = set(graph.order) - set(capacity)
            if missing:
                raise ValueError(f"{graph.name}: no capacity given for {sorted(missing)}")
            self.capacity = {n: int(capacity[n]) for n in graph.order}
        else:
            self.capacity = {n: int(capacity) for n in graph.order}
        self.buffers: dict[str, cl.Buffer] = {}
        for n in graph.order:
            cap = max(1, self.capacity[n])
            self.capacity[n] = cap
            nbytes = cu * cap * graph[n].dtype.itemsize
            self.buffers[n] = cl.Buffer(context, cl.mem_flags.READ_WRITE, nbytes)
        self.status_host = np.zeros(len(graph.order) * 2 * cu, np.uint32)
        self.status = cl.Buffer(context, cl.mem_flags.READ_WRITE, self.status_host.nbytes)
        self._zero = np.zeros_like(self.status_host)

    def args(self, name: str) -> list:
        """The four emulated kernel arguments of channel ``name``: fifo, status, slot, capacity."""
        return [self.buffers[name], self.status, np.uint32(self.graph.slot(name)),
                np.uint32(self.capacity[name])]

    def stage_args(self, channels: Iterable[str]) -> list:
        out: list = []
        for n in channels:
            out.extend(self.args(n))
        return out

    # --- per-run bookkeeping -------------------------------------------------------------------
    def reset(self, queue: cl.CommandQueue) -> None:
        """Zero all counters (enqueued; cheap) so a stage that did not run cannot look healthy."""
        cl.enqueue_copy(queue, self.status, self._zero, is_blocking=False)

    def fetch_status(self, queue: cl.CommandQueue, blocking: bool = True) -> np.ndarray:
        cl.enqueue_copy(queue, self.status_host, self.status, is_blocking=blocking)
        return self.status_host

    def counts(self, name: str, status: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(written, read) per compute unit for channel ``name``."""
        st = self.status_host if status is None else status
        s = self.graph.slot(name)
        cu = self.graph.compute_units
        block = st[s:s + 2 * cu].reshape(cu, 2)
        return block[:, 0].copy(), block[:, 1].copy()

    def check(self, status: np.ndarray | None = None, channels: Iterable[str] | None = None) -> None:
        """Raise ChannelError on overflow, underflow or unconsumed elements."""
        problems = []
        for n in (self.graph.order if channels is None else channels):
            written, read = self.counts(n, status)
            cap = self.capacity[n]
            for cu in range(self.graph.compute_units):
                w, r = int(written[cu]), int(read[cu])
                ch = self.graph[n]
                where = f"{self.graph.name}.{n} (compute unit {cu}, {ch.producer} -> {ch.consumer})"
                if w > cap:
                    problems.append(f"{where}: overflow, {w} elements written into a FIFO of {cap}"
                                    " (excess dropped)")
                elif r > w:
                    problems.append(f"{where}: underflow, {r} elements read but {w} written"
                                    " (on hardware this deadlocks)")
                elif r < w:
                    problems.append(f"{where}: {w - r} of {w} elements left unread")
        if problems:
            raise ChannelError("; ".join(problems))

    # --- the host at one end of a channel (per-stage tests) ------------------------------------
    def host_write(self, queue: cl.CommandQueue, name: str, per_cu: Sequence[np.ndarray]) -> None:
        """Fill FIFO ``name`` as its producer would: ``per_cu[c]`` goes to compute unit ``c``."""
        ch = self.graph[name]
        if ch.producer != HOST:
            raise ValueError(f"{name} is produced by {ch.producer}, not the host")
        cap = self.capacity[name]
        cu = self.graph.compute_units
        if len(per_cu) != cu:
            raise ValueError(f"{name}: need {cu} arrays (one per compute unit), got {len(per_cu)}")
        full = np.zeros(cu * cap, ch.dtype)
        for c, arr in enumerate(per_cu):
            arr = np.asarray(arr, ch.dtype)
            if len(arr) > cap:
                raise ValueError(f"{name}: {len(arr)} elements exceed the capacity {cap}")
            full[c * cap:c * cap + len(arr)] = arr
        cl.enqueue_copy(queue, self.buffers[name], full, is_blocking=True)
        st = self.fetch_status(queue)
        s = self.graph.slot(name)
        for c, arr in enumerate(per_cu):
            st[s + 2 * c] = len(arr)
        cl.enqueue_copy(queue, self.status, st, is_blocking=True)

    def host_read(self, queue: cl.CommandQueue, name: str) -> list[np.ndarray]:
        """Drain FIFO ``name`` as its consumer would; returns one array per compute unit."""
        ch = self.graph[name]
        if ch.consumer != HOST:
            raise ValueError(f"{name} is consumed by {ch.consumer}, not the host")
        cap = self.capacity[name]
        cu = self.graph.compute_units
        full = np.empty(cu * cap, ch.dtype)
        cl.enqueue_copy(queue, full, self.buffers[name], is_blocking=True)
        st = self.fetch_status(queue)
        s = self.graph.slot(name)
        out = []
        for c in range(cu):
            w = int(st[s + 2 * c])
            out.append(full[c * cap:c * cap + min(w, cap)].copy())
            st[s + 2 * c + 1] = w
        cl.enqueue_copy(queue, self.status, st, is_blocking=True)
        return out
