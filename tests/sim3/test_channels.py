"""The Sim(3) pipeline's host channel graph (host/sim3/pipeline.py) against its kernel sources:
the CHANNEL() declarations of kernels/sim3/channels.h and the CH_IN / CH_OUT of every stage
signature (the checks of tests/kernel_sources.py, which tests/test_channels.py makes for the
tracking pipeline)."""
from __future__ import annotations

import pytest

from kernel_sources import check_declarations, check_launcher, check_signatures
from lsdflow.resources import kernel_dir
from lsdflow.sim3.pipeline import CHANNELS, LAUNCHERS, sim3_graph, stage_graph

SIM3_DIR = kernel_dir() / "sim3"


def test_channels_match_the_declarations_in_order_with_their_depths():
    check_declarations(SIM3_DIR / "channels.h", CHANNELS, sim3_graph(compute_units=2, unroll=16))


def test_stage_signatures_match_the_graph_producers_and_consumers():
    check_signatures(SIM3_DIR, CHANNELS)


@pytest.mark.parametrize("launcher", LAUNCHERS, ids=lambda c: c.__name__)
def test_launcher_names_its_channels_in_order_and_its_stage_graph_has_the_host_around(launcher):
    check_launcher(SIM3_DIR, launcher, stage_graph)
