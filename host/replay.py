"""Replaying captured mapping updates: timing them again, and A/B comparisons of variants.

The mapping core's work in one keyframe update depends only on its inputs. :class:`UpdateCapture`
(an observer for :class:`lsdflow.depthmap.DepthMap`) keeps every update's inputs as host arrays;
:func:`replay_updates` runs them again on the same pipeline (``lsdflow bench --repeats``) and
:func:`compare_mapping` runs them on several variants of the mapping parameters and kernel trees,
interleaved, and checks their outputs byte for byte against the first (``lsdflow bench
--compare``, :func:`parse_compare`). Tuning sweeps reuse the same pieces: capture a run once, then
replay its updates on every candidate.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .depthmap import UpdateInputs


class UpdateCapture:
    """DepthMap observer that keeps the inputs of every update, in order (``updates``)."""

    def __init__(self) -> None:
        self.updates: list[UpdateInputs] = []

    def on_update(self, inputs: UpdateInputs) -> None:
        self.updates.append(inputs)

    def __len__(self) -> int:
        return len(self.updates)


class CapturedInputs:
    """Device buffers for the inputs of captured updates (:class:`UpdateCapture`), reused from one
    update to the next: ``args(captured)`` uploads one update's inputs and returns the arguments
    of ``MappingPipeline.update``."""

    def __init__(self, rt) -> None:
        self.rt = rt
        self.bufs: dict = {}

    def _upload(self, name: str, a: np.ndarray):
        import pyopencl as cl

        a = np.ascontiguousarray(a)
        if name not in self.bufs or self.bufs[name].size != a.nbytes:
            self.bufs[name] = cl.Buffer(self.rt.context, cl.mem_flags.READ_WRITE, a.nbytes)
        cl.enqueue_copy(self.rt.queue, self.bufs[name], a)
        return self.bufs[name]

    def args(self, captured: tuple) -> tuple:
        rec, kfi, kfc, refc, flags, u = captured
        return (self._upload("records", rec), self._upload("records_out", rec),
                self._upload("kf_image", kfi), self._upload("kf_cache", kfc),
                self._upload("ref_cache", refc),
                None if flags is None else self._upload("flags", np.ascontiguousarray(flags, np.uint8)),
                u)


def replay_updates(rt, pipe, capture: list[UpdateInputs], repeats: int) -> list[float]:
    """Each captured update run ``repeats`` more times on its very inputs: the median time of each.

    The work of an update depends only on its inputs, so the spread of one update's repeats is the
    machine's own noise (this VM's speed drifts by tens of percent within seconds); the median
    keeps the update-to-update variation that the percentiles are meant to show. The repeats are
    whole passes over the captured updates, so one update's runs lie seconds apart, not in the
    same slow (or fast) moment of the machine.
    """
    import pyopencl as cl

    q = rt.queue
    inputs = CapturedInputs(rt)
    heat = np.empty((pipe.height, pipe.width), np.int32)
    cl.enqueue_copy(q, heat, pipe.heat, is_blocking=True)  # the run's heat map stays as it was
    times: list[list[float]] = [[] for _ in capture]
    for _ in range(repeats):
        for k, captured in enumerate(capture):
            times[k].append(pipe.update(*inputs.args(captured)).ms)
    cl.enqueue_copy(q, pipe.heat, heat, is_blocking=True)
    return [float(np.median(t)) for t in times]


@dataclass
class Variant:
    """One side of ``lsdflow bench --what mapping --compare``."""

    label: str
    params: dict               #: the bench's mapping parameters with this variant's overrides
    kernel_dir: Path | None    #: another kernel tree (None: this checkout's kernels/)


def parse_compare(items: list[str], base: dict) -> list[Variant]:
    """``LABEL=[NAME=VALUE,...][@KERNEL_DIR]`` strings -> variants; raises ParamError / InputError.

    Every variant starts from ``base`` (the bench's mapping parameters: tuning file and
    ``--map-param``). The captured updates hold the caches in the bench's format, so
    MAP_FIXED_POINT must stay as it is. KERNEL_DIR is a tree laid out like ``kernels/``, e.g. a
    ``git worktree`` of another commit's ``kernels``.
    """
    from .errors import InputError, ParamError
    from .mapping.params import MAPPING_PARAMS
    from .params import parse_overrides

    out: list[Variant] = []
    for item in items:
        label, eq, rest = item.partition("=")
        label = label.strip()
        if not eq or not label:
            raise ParamError(f"--compare expects LABEL=[NAME=VALUE,...][@KERNEL_DIR], got {item!r}")
        if any(v.label == label for v in out):
            raise ParamError(f"--compare: the label {label!r} is used twice")
        overrides, at, kdir = rest.partition("@")
        names = [x for x in (t.strip() for t in overrides.split(",")) if x]
        values = dict(base)
        values.update(parse_overrides(names, MAPPING_PARAMS, f"--compare {label}"))
        values = MAPPING_PARAMS.resolve(values, source=f"--compare {label}")
        if int(values["MAP_FIXED_POINT"]) != int(base["MAP_FIXED_POINT"]):
            raise ParamError(f"--compare {label}: MAP_FIXED_POINT must stay "
                             f"{base['MAP_FIXED_POINT']} (the captured caches are in that format)")
        kernel_dir = None
        if at:
            kernel_dir = Path(kdir.strip()).expanduser()
            need = kernel_dir / ("mapping/fused.cl" if values["MAP_VARIANT"] == "fused"
                                 else "mapping/pipeline.cl")
            if not need.is_file():
                raise InputError(f"--compare {label}: {need} is missing (KERNEL_DIR must be laid out "
                                 "like kernels/)")
        out.append(Variant(label, values, kernel_dir))
    return out


def compare_mapping(rt, camera, capture: list[UpdateInputs], variants: list[Variant], repeats: int) -> list[dict]:
    """Every captured update run on every variant, interleaved: each update is run by all variants
    in turn (its inputs uploaded afresh for each), the order reversed every other pass, so that
    the machine's drift (tens of percent within seconds here) falls on all variants alike. Per
    variant: the sum over the updates of each update's minimum, the per-update minima and the
    median and maximum of the per-update medians, and whether records, tracking depth and every
    statistic are byte for byte those of the first variant."""
    from .mapping.pipeline import MappingPipeline

    pipes = [MappingPipeline(rt, camera, v.params, v.kernel_dir) for v in variants]
    inputs = CapturedInputs(rt)
    times = [[[] for _ in capture] for _ in variants]
    differs: list[int | None] = [None for _ in variants]
    first_out: dict[int, tuple] = {}
    for r in range(repeats):
        order = list(range(len(variants)))
        if r % 2:
            order.reverse()
        for k, captured in enumerate(capture):
            for i in order:
                args = inputs.args(captured)  # afresh: records_out must not hold another's output
                res = pipes[i].update(*args)
                times[i][k].append(res.ms)
                if r == 0:
                    d, var = pipes[i].read_depth()
                    got = (pipes[i].read_records(args[1]).tobytes(), d.tobytes(), var.tobytes(),
                           res.stats.tobytes(), res.fstats.tobytes())
                    if i == 0:
                        first_out[k] = got
                    elif got != first_out.get(k, got) and differs[i] is None:
                        differs[i] = k
    out = []
    for i, v in enumerate(variants):
        mins = [min(t) for t in times[i]]
        meds = [float(np.median(t)) for t in times[i]]
        out.append({
            "label": v.label,
            "params": v.params,
            "kernels": str(v.kernel_dir) if v.kernel_dir is not None else None,
            "ms_sum_of_min": float(np.sum(mins)),
            "ms_median_of_medians": float(np.median(meds)) if meds else None,
            "ms_max_of_medians": float(np.max(meds)) if meds else None,
            "ms_per_update_min": [round(m, 3) for m in mins],
            "identical_to_first": differs[i] is None,
            "first_differing_update": differs[i],
        })
    return out
