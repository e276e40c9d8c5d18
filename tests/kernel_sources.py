"""A reduction pipeline's channel graph (host/<pipeline>/pipeline.py ``CHANNELS``) held to its
kernel sources: the CHANNEL() declarations of kernels/<pipeline>/channels.h and the CH_IN /
CH_OUT of every STAGE_KERNEL signature. Shared by tests/test_channels.py (tracking) and
tests/sim3/test_channels.py; import it as ``import kernel_sources`` (``tests/`` is on
``sys.path`` like ``bitexact``).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Callable, Sequence

from lsdflow.channels import HOST, ChannelGraph


def strip_comments(text: str) -> str:
    return re.sub(r"//[^\n]*", "", re.sub(r"/\*.*?\*/", "", text, flags=re.S))


def declared_channels(header: Path) -> list[tuple[str, str, int]]:
    """(name, element struct, depth) of every CHANNEL(...) in a header, in order."""
    text = strip_comments(header.read_text())
    return [(n, t, int(d)) for n, t, d in
            re.findall(r"\bCHANNEL\(\s*(\w+)\s*,\s*(\w+)\s*,\s*(\d+)\s*\)", text)]


def stage_signatures(directory: Path) -> dict[str, list[tuple[str, str, str]]]:
    """kernel -> [(IN|OUT, channel, element struct)] in signature order, for every STAGE_KERNEL."""
    out: dict[str, list[tuple[str, str, str]]] = {}
    for path in sorted(directory.glob("*.cl")):
        text = strip_comments(path.read_text())
        for m in re.finditer(r"\bSTAGE_KERNEL\s+void\s+(\w+)\s*\(", text):
            depth, i = 1, m.end()
            while depth:
                depth += {"(": 1, ")": -1}.get(text[i], 0)
                i += 1
            params = text[m.end():i - 1]
            out[m.group(1)] = re.findall(r"\bCH_(IN|OUT)\(\s*(\w+)\s*,\s*(\w+)\s*\)", params)
    return out


def check_declarations(header: Path, channels: Sequence[tuple], graph: ChannelGraph) -> None:
    """The rows are the header's declarations, and the graph carries their order and depths."""
    declared = declared_channels(header)
    assert declared == [(n, elem, depth) for n, _p, _c, elem, depth in channels]
    assert graph.order == [n for n, _e, _d in declared]
    assert [graph[n].depth for n in graph.order] == [d for _n, _e, d in declared]


def check_signatures(directory: Path, channels: Sequence[tuple]) -> None:
    """Every stage signature's channels are those the rows give its kernel as producer or
    consumer."""
    expected: dict[str, set] = {}
    for name, producer, consumer, elem, _depth in channels:
        expected.setdefault(producer, set()).add(("OUT", name, elem))
        expected.setdefault(consumer, set()).add(("IN", name, elem))
    actual = {k: set(v) for k, v in stage_signatures(directory).items() if v}
    assert actual == expected


def check_launcher(directory: Path, launcher, stage_graph: Callable[..., ChannelGraph]) -> None:
    """The launcher names its channels in signature order, inputs first (check_stage compares
    sets; the bound argument positions need the order too), and its stage graph puts the host
    at every other end."""
    sig = stage_signatures(directory)[launcher.kernel_name]
    assert list(launcher.inputs) + list(launcher.outputs) == [n for _d, n, _e in sig]
    assert all(d == "IN" for d, _n, _e in sig[:len(launcher.inputs)])
    stage = launcher.kernel_name
    g = stage_graph(stage, compute_units=2, unroll=4)
    g.check_stage(stage, launcher.inputs, launcher.outputs)
    assert set(g.order) == set(launcher.inputs) | set(launcher.outputs)
    for c in g.channels.values():
        assert {c.producer, c.consumer} == {stage, HOST}
