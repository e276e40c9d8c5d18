"""The emulated channel layer (kernels/common/channels.h + host/channels.py) on PoCL.

The stages are the test-only kernels of tests/kernels/channel_probe.cl, built with the options
``Runtime.program`` uses (``-I kernels -w``) plus ``-DLSD_CU``; they run through
:class:`lsdflow.stage.StageLauncher` and :class:`lsdflow.channels.Fifos` as a pipeline's would. Compute
unit c of ``probe_produce`` writes ``base + 1000 c + i``, so every element names its partition.

The last tests check the tracking pipeline's channel graph (host/tracking/pipeline.py) against
its kernel sources: the CHANNEL() declarations and the CH_IN / CH_OUT of every stage signature.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.resources import kernel_dir
from lsdflow.channels import HOST, Channel, ChannelGraph, Fifos
from lsdflow.errors import ChannelError, DeviceError
from lsdflow.opencl import Runtime
from lsdflow.stage import StageLauncher
from kernel_sources import check_declarations, check_launcher, check_signatures
from lsdflow.tracking.pipeline import CHANNELS, stage_graph, tracking_graph
from lsdflow.tracking.accumulate import TrackAccumulate
from lsdflow.tracking.interp import TrackInterp
from lsdflow.tracking.project import TrackProject
from lsdflow.tracking.read import TrackRead
from lsdflow.tracking.residual import TrackResidual

KERNEL_DIR = kernel_dir()

PROBE_SOURCE = Path(__file__).resolve().parent / "kernels" / "channel_probe.cl"
BASE = 7  #: the producer's first value
CANARY = np.uint32(0xDEADBEEF)
TRACKING_LAUNCHERS = (TrackRead, TrackProject, TrackInterp, TrackResidual, TrackAccumulate)


class ProbeProduce(StageLauncher):
    kernel_name = "probe_produce"
    args = ("n", "base")
    outputs = ("ch_probe",)


class ProbeConsume(StageLauncher):
    kernel_name = "probe_consume"
    args = ("m", "sums", "seen")
    inputs = ("ch_probe",)


class ProbeRelay(StageLauncher):
    kernel_name = "probe_relay"
    args = ("n",)
    inputs = ("ch_probe",)
    outputs = ("ch_relayed",)


# --------------------------------------------------------------------------------- fixtures ---
@pytest.fixture(scope="module")
def rt() -> Runtime:
    try:
        return Runtime()
    except DeviceError as exc:
        pytest.skip(f"no OpenCL device: {exc}")


@pytest.fixture(scope="module")
def probe(rt: Runtime):
    """probe(compute_units) -> the built channel_probe program (built once per CU count)."""
    built: dict[int, cl.Program] = {}

    def get(compute_units: int) -> cl.Program:
        if compute_units not in built:
            options = [f"-I{KERNEL_DIR}", "-w", f"-DLSD_CU={compute_units}"]
            source = PROBE_SOURCE.read_text()
            built[compute_units] = cl.Program(rt.context, source).build(options=options)
        return built[compute_units]

    return get


def chain_graph(compute_units: int) -> ChannelGraph:
    return ChannelGraph("probe",
                        [Channel("ch_probe", "probe_produce", "probe_consume", np.uint32, 16)],
                        compute_units)


def relay_graph(compute_units: int) -> ChannelGraph:
    return ChannelGraph("relay", [Channel("ch_probe", HOST, "probe_relay", np.uint32, 16),
                                  Channel("ch_relayed", "probe_relay", HOST, np.uint32, 16)],
                        compute_units)


def expected_values(cu: int, count: int) -> np.ndarray:
    return (BASE + 1000 * cu + np.arange(count)).astype(np.uint32)


class Chain:
    """probe_produce -> probe_consume over one Fifos, with the consumer's outputs."""

    def __init__(self, rt: Runtime, program: cl.Program, fifos: Fifos, m: int):
        self.rt = rt
        self.cu = fifos.graph.compute_units
        self.fifos = fifos
        self.m = m
        mf = cl.mem_flags
        self.sums = cl.Buffer(rt.context, mf.READ_WRITE, 4 * self.cu)
        self.seen = cl.Buffer(rt.context, mf.READ_WRITE, 4 * self.cu * max(m, 1))
        self.produce = ProbeProduce(program, fifos)
        self.consume = ProbeConsume(program, fifos)

    def run(self, n: int, produce: bool = True, consume: bool = True,
            reset: bool = True) -> np.ndarray:
        """Enqueue the chain (n written, m read per CU) and return the fetched status counters."""
        q = self.rt.queue
        if reset:
            self.fifos.reset(q)
        if produce:
            self.produce(q, self.cu, n=np.uint32(n), base=np.uint32(BASE))
        if consume:
            self.consume(q, self.cu, m=np.uint32(self.m), sums=self.sums, seen=self.seen)
        return self.fifos.fetch_status(q)

    def outputs(self) -> tuple[np.ndarray, np.ndarray]:
        sums = np.empty(self.cu, np.uint32)
        seen = np.empty((self.cu, max(self.m, 1)), np.uint32)
        cl.enqueue_copy(self.rt.queue, sums, self.sums)
        cl.enqueue_copy(self.rt.queue, seen, self.seen, is_blocking=True)
        return sums, seen[:, :self.m]


def guard_fifo(rt: Runtime, fifos: Fifos, name: str, guard: int) -> cl.Buffer:
    """Put FIFO ``name`` at the start of a larger buffer whose every element is CANARY.

    The FIFO becomes a sub-buffer of its real size (compute units x capacity); the ``guard``
    elements after it are memory a write past the capacity would hit. Call before building the
    launchers (they bind the buffers). Returns the whole buffer.
    """
    itemsize = fifos.graph[name].dtype.itemsize
    fifo_elems = fifos.graph.compute_units * fifos.capacity[name]
    total = np.full(fifo_elems + guard, CANARY, np.uint32)
    mf = cl.mem_flags
    parent = cl.Buffer(rt.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=total)
    fifos.buffers[name] = parent.get_sub_region(0, fifo_elems * itemsize)
    return parent


def read_u32(rt: Runtime, buf: cl.Buffer) -> np.ndarray:
    out = np.empty(buf.size // 4, np.uint32)
    cl.enqueue_copy(rt.queue, out, buf, is_blocking=True)
    return out


# ------------------------------------------------------------------- the emulated FIFOs ---
@pytest.mark.parametrize("cu", [1, 2])
def test_chain_passes_every_value_in_order_within_its_partition(rt, probe, cu):
    n = 37
    fifos = chain_graph(cu).allocate(rt.context, n)
    chain = Chain(rt, probe(cu), fifos, m=n)
    chain.run(n)
    sums, seen = chain.outputs()
    for c in range(cu):
        np.testing.assert_array_equal(seen[c], expected_values(c, n))
        assert sums[c] == expected_values(c, n).sum(dtype=np.uint32)


@pytest.mark.parametrize("cu", [1, 2])
def test_check_passes_on_a_balanced_run_and_counts_per_compute_unit(rt, probe, cu):
    n = 20
    fifos = chain_graph(cu).allocate(rt.context, n)
    status = Chain(rt, probe(cu), fifos, m=n).run(n)
    fifos.check(status)
    written, read = fifos.counts("ch_probe", status)
    np.testing.assert_array_equal(written, [n] * cu)
    np.testing.assert_array_equal(read, [n] * cu)


@pytest.mark.parametrize("cu", [1, 2])
def test_overflow_raises_naming_channel_compute_unit_and_counts(rt, probe, cu):
    cap, n = 8, 13
    fifos = chain_graph(cu).allocate(rt.context, cap)
    status = Chain(rt, probe(cu), fifos, m=cap).run(n)
    with pytest.raises(ChannelError) as err:
        fifos.check(status)
    msg = str(err.value)
    assert "probe.ch_probe" in msg and "overflow" in msg
    assert "probe_produce -> probe_consume" in msg
    for c in range(cu):
        assert f"compute unit {c}" in msg
    assert f"{n} elements written into a FIFO of {cap}" in msg


@pytest.mark.parametrize("cu", [1, 2])
def test_overflow_keeps_the_first_elements_and_leaves_memory_past_the_fifo_untouched(rt, probe, cu):
    cap, n, guard = 8, 29, 64
    fifos = chain_graph(cu).allocate(rt.context, cap)
    whole = guard_fifo(rt, fifos, "ch_probe", guard)
    Chain(rt, probe(cu), fifos, m=cap).run(n)
    mem = read_u32(rt, whole)
    for c in range(cu):
        np.testing.assert_array_equal(mem[c * cap:(c + 1) * cap], expected_values(c, cap))
    assert np.all(mem[cu * cap:] == CANARY), "a write past the FIFO's capacity reached the guard"


def test_overflow_of_one_compute_unit_leaves_the_next_partition_untouched(rt, probe):
    cap, n = 8, 19
    fifos = chain_graph(2).allocate(rt.context, cap)
    whole = guard_fifo(rt, fifos, "ch_probe", guard=16)
    producer = ProbeProduce(probe(2), fifos)
    # only compute unit 0 runs: nothing else writes compute unit 1's slice
    producer(rt.queue, compute_units=1, n=np.uint32(n), base=np.uint32(BASE))
    mem = read_u32(rt, whole)
    np.testing.assert_array_equal(mem[:cap], expected_values(0, cap))
    assert np.all(mem[cap:] == CANARY), "compute unit 0 wrote into compute unit 1's partition"


def test_underflow_raises_and_reports_the_counts(rt, probe):
    fifos = chain_graph(1).allocate(rt.context, 16)
    status = Chain(rt, probe(1), fifos, m=9).run(5)
    with pytest.raises(ChannelError, match=r"underflow, 9 elements read but 5 written"):
        fifos.check(status)


def test_unread_elements_raise(rt, probe):
    fifos = chain_graph(1).allocate(rt.context, 16)
    status = Chain(rt, probe(1), fifos, m=5).run(9)
    with pytest.raises(ChannelError, match=r"4 of 9 elements left unread"):
        fifos.check(status)


def test_reset_zeroes_the_counters(rt, probe):
    fifos = chain_graph(2).allocate(rt.context, 16)
    chain = Chain(rt, probe(2), fifos, m=10)
    chain.run(10)
    assert fifos.status_host.any()
    fifos.reset(rt.queue)
    assert not fifos.fetch_status(rt.queue).any()


def test_after_reset_a_producer_that_did_not_run_is_detected(rt, probe):
    fifos = chain_graph(1).allocate(rt.context, 16)
    chain = Chain(rt, probe(1), fifos, m=10)
    fifos.check(chain.run(10))
    # second pass: the producer is skipped; stale counters from the first pass would look healthy
    status = chain.run(10, produce=False)
    with pytest.raises(ChannelError, match=r"underflow, 10 elements read but 0 written"):
        fifos.check(status)


def test_without_reset_stale_counters_hide_a_missing_producer(rt, probe):
    """The reason reset exists: the same skipped producer, no reset, and check stays silent."""
    fifos = chain_graph(1).allocate(rt.context, 16)
    chain = Chain(rt, probe(1), fifos, m=10)
    chain.run(10)
    fifos.check(chain.run(10, produce=False, reset=False))


@pytest.mark.parametrize("cu", [1, 2])
def test_host_write_and_host_read_round_trip_through_a_stage(rt, probe, cu):
    n, cap = 11, 16
    rng = np.random.default_rng(5)
    fifos = relay_graph(cu).allocate(rt.context, cap)
    relay = ProbeRelay(probe(cu), fifos)
    inputs = [rng.integers(0, 1 << 20, n).astype(np.uint32) for _ in range(cu)]
    fifos.reset(rt.queue)
    fifos.host_write(rt.queue, "ch_probe", inputs)
    relay(rt.queue, cu, n=np.uint32(n))
    out = fifos.host_read(rt.queue, "ch_relayed")
    assert len(out) == cu
    for c in range(cu):
        np.testing.assert_array_equal(out[c], 3 * inputs[c] + 1)
    fifos.check()


def test_host_write_refuses_a_channel_a_stage_produces(rt):
    fifos = chain_graph(1).allocate(rt.context, 4)
    with pytest.raises(ValueError, match="produced by probe_produce"):
        fifos.host_write(rt.queue, "ch_probe", [np.arange(3, dtype=np.uint32)])


def test_host_write_refuses_more_elements_than_the_capacity(rt):
    fifos = relay_graph(1).allocate(rt.context, 4)
    with pytest.raises(ValueError, match="exceed the capacity 4"):
        fifos.host_write(rt.queue, "ch_probe", [np.arange(5, dtype=np.uint32)])


def test_host_read_refuses_a_channel_a_stage_consumes(rt):
    fifos = relay_graph(1).allocate(rt.context, 4)
    with pytest.raises(ValueError, match="consumed by probe_relay"):
        fifos.host_read(rt.queue, "ch_probe")


# -------------------------------------------------------------- the channel graph itself ---
def three_stage_graph() -> ChannelGraph:
    return ChannelGraph("g", [Channel("ch_a_to_b", "a", "b", np.float32),
                              Channel("ch_b_to_c", "b", "c", np.float32),
                              Channel("ch_a_to_c", "a", "c", np.float32)])


def test_check_stage_accepts_the_declared_channels_in_any_order():
    g = three_stage_graph()
    g.check_stage("a", [], ["ch_a_to_c", "ch_a_to_b"])
    g.check_stage("b", ["ch_a_to_b"], ["ch_b_to_c"])
    g.check_stage("c", ["ch_b_to_c", "ch_a_to_c"], [])


@pytest.mark.parametrize("stage, inputs, outputs, message", [
    ("c", ["ch_a_to_b"], [], "consumed by b, not c"),            # wrong consumer
    ("b", [], ["ch_a_to_b"], "produced by a, not b"),            # wrong producer
    ("c", ["ch_b_to_c"], [], "but the graph has"),               # an input missing
    ("a", [], ["ch_a_to_b"], "but the graph has"),               # an output missing
    ("b", ["ch_a_to_b", "ch_a_to_b"], ["ch_b_to_c"], "more than once"),  # named twice
    ("b", ["ch_a_to_b", "ch_x_to_b"], ["ch_b_to_c"], "unknown channels"),
])
def test_check_stage_rejects(stage, inputs, outputs, message):
    with pytest.raises(ValueError, match=message):
        three_stage_graph().check_stage(stage, inputs, outputs)


def test_launcher_refuses_channels_the_graph_gives_another_stage(rt, probe):
    class WrongSide(StageLauncher):
        kernel_name = "probe_consume"
        args = ("m", "sums", "seen")
        outputs = ("ch_probe",)

    with pytest.raises(ValueError, match="produced by probe_produce, not probe_consume"):
        WrongSide(probe(1), chain_graph(1).allocate(rt.context, 4))


def test_channel_rejects_a_name_without_the_ch_prefix():
    with pytest.raises(ValueError, match="start with ch_"):
        Channel("read_to_project", "a", "b", np.float32)


def test_graph_rejects_duplicate_channel_names():
    with pytest.raises(ValueError, match="duplicate"):
        ChannelGraph("g", [Channel("ch_x", "a", "b", np.float32),
                           Channel("ch_x", "b", "c", np.float32)])


def test_status_slots_follow_the_declaration_order_two_counters_per_compute_unit():
    g = ChannelGraph("g", list(three_stage_graph().channels.values()), compute_units=3)
    assert [g.slot(n) for n in g.order] == [0, 6, 12]


# ------------------------------------------------ tracking: host graph vs kernel sources ---
def test_tracking_channels_match_the_channel_declarations_in_order_with_their_depths():
    check_declarations(KERNEL_DIR / "tracking" / "channels.h", CHANNELS,
                       tracking_graph(compute_units=2, unroll=16))


def test_tracking_stage_signatures_match_the_graph_producers_and_consumers():
    check_signatures(KERNEL_DIR / "tracking", CHANNELS)


@pytest.mark.parametrize("launcher", TRACKING_LAUNCHERS, ids=lambda c: c.__name__)
def test_tracking_launcher_names_its_channels_in_order_and_its_stage_graph_has_the_host_around(
        launcher):
    check_launcher(KERNEL_DIR / "tracking", launcher, stage_graph)
