"""The Sim(3) pipeline's host channel graph (host/sim3/pipeline.py) against its kernel sources:
the CHANNEL() declarations of kernels/sim3/channels.h and the CH_IN / CH_OUT of every stage
signature (the same checks tests/test_channels.py makes for the tracking pipeline)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from lsdflow.channels import HOST
from lsdflow.resources import kernel_dir
from lsdflow.sim3.pipeline import CHANNELS, LAUNCHERS, sim3_graph, stage_graph

SIM3_DIR = kernel_dir() / "sim3"


def strip_comments(text: str) -> str:
    return re.sub(r"//[^\n]*", "", re.sub(r"/\*.*?\*/", "", text, flags=re.S))


def declared_channels(header: Path) -> list[tuple[str, str, int]]:
    text = strip_comments(header.read_text())
    return [(n, t, int(d)) for n, t, d in
            re.findall(r"\bCHANNEL\(\s*(\w+)\s*,\s*(\w+)\s*,\s*(\d+)\s*\)", text)]


def stage_signatures(directory: Path) -> dict[str, list[tuple[str, str, str]]]:
    out: dict[str, list[tuple[str, str, str]]] = {}
    for path in sorted(directory.glob("*.cl")):
        text = strip_comments(path.read_text())
        for m in re.finditer(r"\bSTAGE_KERNEL\s+void\s+(\w+)\s*\(", text):
            depth, i = 1, m.end()
            while depth:
                depth += {"(": 1, ")": -1}.get(text[i], 0)
                i += 1
            out[m.group(1)] = re.findall(r"\bCH_(IN|OUT)\(\s*(\w+)\s*,\s*(\w+)\s*\)",
                                         text[m.end():i - 1])
    return out


def test_channels_match_the_declarations_in_order_with_their_depths():
    assert declared_channels(SIM3_DIR / "channels.h") == [(n, e, d) for n, _p, _c, e, d in CHANNELS]
    g = sim3_graph(compute_units=2, unroll=16)
    assert g.order == [n for n, *_ in CHANNELS]


def test_stage_signatures_match_the_graph_producers_and_consumers():
    expected: dict[str, set] = {}
    for name, producer, consumer, elem, _depth in CHANNELS:
        expected.setdefault(producer, set()).add(("OUT", name, elem))
        expected.setdefault(consumer, set()).add(("IN", name, elem))
    actual = {k: set(v) for k, v in stage_signatures(SIM3_DIR).items() if v}
    assert actual == expected


@pytest.mark.parametrize("launcher", LAUNCHERS, ids=lambda c: c.__name__)
def test_launcher_names_its_channels_in_signature_order(launcher):
    sig = stage_signatures(SIM3_DIR)[launcher.kernel_name]
    assert list(launcher.inputs) + list(launcher.outputs) == [n for _d, n, _e in sig]
    assert all(d == "IN" for d, _n, _e in sig[:len(launcher.inputs)])
    g = stage_graph(launcher.kernel_name, compute_units=2, unroll=4)
    g.check_stage(launcher.kernel_name, launcher.inputs, launcher.outputs)
    for c in g.channels.values():
        assert {c.producer, c.consumer} == {launcher.kernel_name, HOST}
