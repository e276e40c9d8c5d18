"""The channel graph of the mapping pipeline (kernels/mapping/channels.h), for the host.

``mapping_graph`` is the whole pipeline; ``stage_graph`` puts the host at both ends of one
stage, so that a test can feed that stage and drain it exactly as its neighbours would.
"""
from __future__ import annotations

from ..channels import HOST, Channel, ChannelGraph
from .types import fast_dtypes, slow_dtypes

#: (channel, producer, consumer, element struct, hardware depth), as in kernels/mapping/channels.h
CHANNELS = [
    ("ch_unpack_to_check", "map_unpack", "map_check", "map_unpacked", 64),
    ("ch_check_to_epipolar", "map_check", "map_epipolar", "map_checked", 64),
    ("ch_epipolar_to_generate", "map_epipolar", "map_generate", "map_job", 256),
    ("ch_epipolar_to_depth", "map_epipolar", "map_depth", "map_epl", 1024),
    ("ch_generate_to_fetch", "map_generate", "map_fetch", "map_points", 64),
    ("ch_generate_to_lpu", "map_generate", "map_lpu", "map_job", 64),
    ("ch_fetch_to_subpixel", "map_fetch", "map_subpixel", "map_window", 64),
    ("ch_subpixel_to_lpu", "map_subpixel", "map_lpu", "map_samples", 64),
    ("ch_lpu_to_depth", "map_lpu", "map_depth", "map_match", 256),
    ("ch_depth_to_integrate", "map_depth", "map_integrate", "map_obs", 64),
    ("ch_integrate_to_fill", "map_integrate", "map_fill", "map_px", 64),
    ("ch_fill_to_regularize", "map_fill", "map_regularize", "map_px", 64),
    ("ch_regularize_to_pack", "map_regularize", "map_pack", "map_px", 64),
]

#: stages in pipeline order
STAGES = ["map_unpack", "map_check", "map_epipolar", "map_generate", "map_fetch", "map_subpixel",
          "map_lpu", "map_depth", "map_integrate", "map_fill", "map_regularize", "map_pack"]


def element_dtypes(unroll: int, fast_unroll: int, fixed_point: bool) -> dict:
    d = dict(slow_dtypes(unroll))
    d.update(fast_dtypes(fast_unroll, fixed_point))
    return d


def mapping_graph(compute_units: int, unroll: int, fast_unroll: int, fixed_point: bool) -> ChannelGraph:
    dt = element_dtypes(unroll, fast_unroll, fixed_point)
    return ChannelGraph("mapping", [Channel(n, p, c, dt[e], d) for n, p, c, e, d in CHANNELS],
                        compute_units)


def stage_graph(stage: str, compute_units: int, unroll: int, fast_unroll: int,
                fixed_point: bool) -> ChannelGraph:
    """The mapping graph restricted to ``stage``'s channels, the host at their other ends."""
    chans = []
    for c in mapping_graph(compute_units, unroll, fast_unroll, fixed_point).channels.values():
        if stage in (c.producer, c.consumer):
            chans.append(Channel(c.name, c.producer if c.producer == stage else HOST,
                                 c.consumer if c.consumer == stage else HOST, c.dtype, c.depth))
    return ChannelGraph(f"mapping[{stage}]", chans, compute_units)
