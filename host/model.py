"""Analytic FPGA design-point model of the tracking and mapping cores (``lsdflow model``).

The thesis (Boikos 2019, ``/work/shared/reference/thesis-boikos-2019.txt``; citations below give
section, printed page and line of that text file) sizes its accelerators by a processing *rate*
per unit: the tracking core streams 1 keypoint per 4, 3 or 2 cycles (ch. 4), the mapping core
runs a slow part at 1 pixel per 5 cycles and a fast scan part at 1 scan step per cycle (ch. 5).
This module turns a measured workload (a ``stats.json`` of ``lsdflow run``/``demo``, or the JSON
of ``lsdflow bench``) and such a design point into predicted cycles and milliseconds per frame
and per map update, and names the stage that bounds each.

Tracking, per frame (Algorithm 6, Fig. 4.2): for every pyramid level the current frame is loaded
into the frame cache once (§4.2.2, p. 106, l. 5965), then the core makes one pass over the
level's keypoints per evaluation (``evaluations`` in stats.json: the LM loop's core passes,
accepted and rejected steps alike). One pass costs::

    ceil(N_l / r_min) + pipeline_depth + combine + call_overhead

where ``r_min`` is the lowest rate of the stages in series: the two input units (bytes of a
keypoint per port over the port's bytes per cycle: 12 B (x, y, z) and 8 B (I, var) over 64-bit
ports = 2/3 and 1 keypoint per cycle, §4.3.2, p. 118, l. 6627) and the four compute stages
(projection, interpolation, error, linear system). The frame is the sum over levels of
``cache_load + E_l * pass``. Only the core is modelled: the host's memory copy of the keypoints
(9.49 -> 18.34 ms in §4.3.1) and the 6x6 solve on the CPU are not.

Mapping, per update (Algorithm 7, Fig. 5.2, Fig. 5.9): every keyframe pixel streams through the
whole pipeline (a point that fails a check still flows on, §5.3.2, p. 137). Stage totals:

* ``pre``/``post``: the units before/after the fast part, ``P / slow_rate`` (P = width*height);
* ``fast``: a pixel without a scan is forwarded in ``skip_cycles`` (1, §5.3.3, p. 143), a pixel
  whose scan has k steps takes ``scan_setup_cycles + ceil(k / fast_rate)`` (from the exact
  scan-step histogram of stats.json when present);
* ``read``/``write``: the 192-bit keyframe record over one 64-bit port each way (3 cycles/pixel).

**FIFO decoupling** (what the prediction assumes): the FIFOs between the parts are taken as
deep enough that each part runs at its own rate, so an update takes
``max(stage totals) + fill/drain + overhead`` (``cycles``). That is exact when scans are spread
evenly; a cluster of long scans that outgrows the FIFOs stalls the slow part and costs more. The
opposite extreme, no FIFO at all ("assuming all buffers are full", §5.3.4, p. 146, l. 8143),
is reported as ``coupled_cycles``: every pixel then takes the longest of its stage intervals,
``sum_p max(1/slow_rate, fast_p, 1/post_rate, memory)``. The real pipeline lies between the
two; the histogram carries no pixel order, so nothing finer can be said from stats.json.
Fill/drain is ``pipeline_depth`` plus the filters' row-buffer priming, 4 rows at the post rate
(§5.3.2, p. 140, l. 7809); overhead is the tracked-frame cache load (Algorithm 7, l. 7151) and a
per-call constant.

Numbers the thesis does not give (pipeline depths, per-call overhead) are marked *assumed*
below; ``docs/model.md`` compares the model with every figure the thesis does give.
"""
from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping

from . import constants as C
from .errors import InputError, ParamError

__all__ = [
    "TrackingDesignPoint", "MappingDesignPoint", "TrackingFrame", "TrackingWorkload",
    "MapUpdateLoad", "MappingWorkload", "parse_rate", "tracking_frame_cycles",
    "mapping_update_cycles", "predict_tracking", "predict_mapping", "cmd_model",
    "add_model_arguments", "main_model", "format_result",
]


# ---------------------------------------------------------------------------------------------
# rates and checks
# ---------------------------------------------------------------------------------------------
def parse_rate(value: Any, name: str) -> Fraction:
    """A rate (items per cycle) as an exact fraction: ``Fraction``, int, float, ``"1/3"``,
    ``"0.5"``. Raises ParamError unless it is a finite number > 0."""
    try:
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, Fraction):
            r = value
        elif isinstance(value, int):
            r = Fraction(value)
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise ValueError
            r = Fraction(repr(value))
        else:
            r = Fraction(str(value).strip())
    except (ValueError, ZeroDivisionError, TypeError):
        raise ParamError(f"{name} = {value!r}: expected a rate such as 1/3 or 0.5 "
                         "(items per cycle)") from None
    if r <= 0:
        raise ParamError(f"{name} = {value!r}: a rate must be > 0 items per cycle")
    return r


def _check_positive_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise ParamError(f"{name} = {value!r}: must be a number > 0")
    return float(value)


def _check_count(name: str, value: Any, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ParamError(f"{name} = {value!r}: must be an integer >= {minimum}")
    return value


def _ceil(x: Fraction | int) -> int:
    return int(math.ceil(x))


def _fmt_rate(r: Fraction) -> str:
    return str(r)  # "1/3", "2", ...


def _ms(cycles: int | float, clock_mhz: float) -> float:
    return float(cycles) / (clock_mhz * 1e3)


# ---------------------------------------------------------------------------------------------
# design points
# ---------------------------------------------------------------------------------------------
_TRACK_RATES = ("project_rate", "interp_rate", "error_rate", "lsg_rate")


@dataclass(frozen=True)
class TrackingDesignPoint:
    """One design point of the tracking core (thesis ch. 4). Defaults: the implemented point.

    Rates are keypoints per cycle (exact fractions); cycle counts are integers.
    """

    #: clock in MHz: 111 MHz achieved for the 1/3 point (§4.3, p. 116, l. 6523).
    clock_mhz: float = 111.0
    #: Image-frame projection, keypoints/cycle. 1/3: "a throughput of one Keypoint per 3 cycles
    #: was selected" (§4.3, p. 116, l. 6517; Fig. 4.8 scans 1/4, 1/3, 1/2, p. 117, l. 6595).
    project_rate: Fraction = Fraction(1, 3)
    #: Sub-pixel interpolation (with the 4x4 frame-cache window), keypoints/cycle; 1/3 as above.
    interp_rate: Fraction = Fraction(1, 3)
    #: Error calculation (residual, weights, sums), keypoints/cycle; 1/3 as above.
    error_rate: Fraction = Fraction(1, 3)
    #: Linear-system generation (21 + 6 accumulations), keypoints/cycle; 1/3 as above.
    lsg_rate: Fraction = Fraction(1, 3)
    #: bytes per cycle of one input port: 64-bit AXI HP ports (§4.4, p. 121).
    input_port_bytes_per_cycle: int = 8
    #: bytes of one keypoint read through each input unit: (x, y, z) 3 floats and (I, var) 2
    #: floats (§4.2.2, p. 106). With 8 B/cycle: 2/3 and 1 keypoint per cycle, "the input
    #: currently provides 2 Keypoints per 3 cycles" (§4.3.2, p. 118, l. 6627).
    keypoint_bytes_per_port: tuple = (12, 8)
    #: frame-cache fill, bytes/cycle: "8 successive 8-bit pixel values as a 64-bit word per
    #: cycle" (§4.2.3, p. 113, l. 6377); the cache is filled once per level and frame (l. 5965).
    frame_cache_bytes_per_cycle: int = 8
    #: bytes per cached pixel (8-bit pixels, l. 6377).
    pixel_bytes: int = 1
    #: fill + drain of one pass, cycles: latency of the last keypoint through all stages.
    #: *Assumed* (the thesis gives no figure; adder latency 5-7 cycles, l. 6069).
    pipeline_depth_cycles: int = 200
    #: final combination of the accumulator banks per pass, cycles: "in the tens of cycles"
    #: (§4.2.2, p. 108, l. 6079).
    combine_cycles: int = 30
    #: per-pass constant for the start/done handshake over the GP port and the write-back of
    #: A, b and the error sums, cycles. *Assumed* 0 (not given by the thesis).
    call_overhead_cycles: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "clock_mhz",
                           _check_positive_number("tracking clock_mhz", self.clock_mhz))
        for name in _TRACK_RATES:
            object.__setattr__(self, name, parse_rate(getattr(self, name), f"tracking {name}"))
        _check_count("tracking input_port_bytes_per_cycle", self.input_port_bytes_per_cycle, 1)
        ports = tuple(self.keypoint_bytes_per_port)
        if not ports:
            raise ParamError("tracking keypoint_bytes_per_port: needs at least one input port")
        for i, b in enumerate(ports):
            _check_count(f"tracking keypoint_bytes_per_port[{i}]", b, 1)
        object.__setattr__(self, "keypoint_bytes_per_port", ports)
        _check_count("tracking frame_cache_bytes_per_cycle", self.frame_cache_bytes_per_cycle, 1)
        _check_count("tracking pixel_bytes", self.pixel_bytes, 1)
        for name in ("pipeline_depth_cycles", "combine_cycles", "call_overhead_cycles"):
            _check_count(f"tracking {name}", getattr(self, name))

    def stage_rates(self) -> dict[str, Fraction]:
        """Keypoints per cycle of every stage in series, input units first."""
        rates = {f"input{i}": Fraction(self.input_port_bytes_per_cycle, b)
                 for i, b in enumerate(self.keypoint_bytes_per_port)}
        rates.update(project=self.project_rate, interp=self.interp_rate, error=self.error_rate,
                     lsg=self.lsg_rate)
        return rates

    def with_compute_rate(self, rate: Any) -> "TrackingDesignPoint":
        """The same point with all four compute stages at ``rate`` (e.g. "1/2")."""
        r = parse_rate(rate, "tracking compute_rate")
        return replace(self, **{n: r for n in _TRACK_RATES})

    def as_json(self) -> dict:
        d = asdict(self)
        for n in _TRACK_RATES:
            d[n] = _fmt_rate(d[n])
        d["keypoint_bytes_per_port"] = list(self.keypoint_bytes_per_port)
        return d


_MAP_RATES = ("slow_rate", "fast_rate", "post_rate")


@dataclass(frozen=True)
class MappingDesignPoint:
    """One design point of the mapping core (thesis ch. 5). Defaults: the implemented point.

    ``slow_rate`` and ``post_rate`` are pixels per cycle, ``fast_rate`` scan samples (steps) per
    cycle, all exact fractions; cycle counts are integers.
    """

    #: clock in MHz: both accelerators run "setting the target frequency to 100 MHz" (§5.4.3,
    #: p. 149, l. 8301; the mapping core alone met timing at 125 MHz, l. 8277).
    clock_mhz: float = 100.0
    #: units before the fast part (unpack, check, epipolar line), pixels/cycle: "a processing
    #: rate of one target point per 5 cycles in all the other units" (§5.3.4, p. 146, l. 8159;
    #: Fig. 5.2 "Keypoint Per 5 Cycles", p. 132, l. 7387).
    slow_rate: Fraction = Fraction(1, 5)
    #: fast part, scan steps per cycle: "one scan/interpolation per cycle in the fast-rate
    #: pipeline" (§5.3.4, p. 146, l. 8159).
    fast_rate: Fraction = Fraction(1)
    #: units after the fast part (depth, integration, filters, pack), pixels/cycle; ``None`` =
    #: ``slow_rate`` ("the same or slightly slower processing rate", §5.3.3, p. 144).
    post_rate: Fraction | None = None
    #: fast-part cycles of a pixel without a scan: forwarded "in a single cycle" (§5.3.3,
    #: p. 143, l. 7953).
    skip_cycles: int = 1
    #: extra fast-part cycles per scanned pixel on top of its steps. 0 as in the thesis's own
    #: sizing (11 cycles for 11 steps, §5.3.4, p. 146, l. 8155); 4 would count this project's 4
    #: priming samples of the 5-point pattern (MAX_SAMPLES = MAX_STEPS + 4).
    scan_setup_cycles: int = 0
    #: bytes of one keyframe record: "precisely 192 bits", 3 words of 64 (§5.3.2, p. 132, l. 7421).
    record_bytes: int = 24
    #: read port, bytes/cycle: one 64-bit request per cycle per HP port (§5.3.3, p. 141,
    #: l. 7851); 24 B over 8 B/cycle = "Keypoint Per 3 Cycles" of Fig. 5.2 (l. 7341).
    read_port_bytes_per_cycle: int = 8
    #: write port, bytes/cycle (output bandwidth "designed to specs similar to the input", §5.3.1).
    write_port_bytes_per_cycle: int = 8
    #: row-buffer priming of the two filters: "the time to receive 4 rows of the Keyframe"
    #: (§5.3.2, p. 140, l. 7809).
    filter_latency_rows: int = 4
    #: fill + drain of the rest of the pipeline, cycles. *Assumed* (not given by the thesis).
    pipeline_depth_cycles: int = 200
    #: cache fill, bytes/cycle (one 64-bit word of 8 pixels per cycle, as the tracking cache).
    frame_cache_bytes_per_cycle: int = 8
    #: bytes per cached pixel.
    pixel_bytes: int = 1
    #: frame caches filled per update: the tracked frame every update, the keyframe image only
    #: when a new keyframe was made (Algorithm 7, p. 129, l. 7151-7153).
    frame_caches_per_update: int = 1
    #: per-update constant (start/done over the GP port, statistics write-back), cycles.
    #: *Assumed* 0.
    call_overhead_cycles: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "clock_mhz",
                           _check_positive_number("mapping clock_mhz", self.clock_mhz))
        object.__setattr__(self, "slow_rate", parse_rate(self.slow_rate, "mapping slow_rate"))
        object.__setattr__(self, "fast_rate", parse_rate(self.fast_rate, "mapping fast_rate"))
        post = self.slow_rate if self.post_rate is None else self.post_rate
        object.__setattr__(self, "post_rate", parse_rate(post, "mapping post_rate"))
        for name in ("record_bytes", "read_port_bytes_per_cycle", "write_port_bytes_per_cycle",
                     "frame_cache_bytes_per_cycle", "pixel_bytes"):
            _check_count(f"mapping {name}", getattr(self, name), 1)
        for name in ("skip_cycles", "scan_setup_cycles", "filter_latency_rows",
                     "pipeline_depth_cycles", "frame_caches_per_update", "call_overhead_cycles"):
            _check_count(f"mapping {name}", getattr(self, name))

    def as_json(self) -> dict:
        d = asdict(self)
        for n in _MAP_RATES:
            d[n] = _fmt_rate(d[n])
        return d


# ---------------------------------------------------------------------------------------------
# workloads
# ---------------------------------------------------------------------------------------------
def _field(d: Mapping, key: str, where: str) -> Any:
    if not isinstance(d, Mapping) or key not in d:
        raise InputError(f"{where}: missing field {key!r}")
    return d[key]


def _int_field(d: Mapping, key: str, where: str) -> int:
    v = _field(d, key, where)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0 or \
            (isinstance(v, float) and not (math.isfinite(v) and v == int(v))):
        raise InputError(f"{where}: field {key!r} = {v!r}: expected a count >= 0")
    return int(v)


def _level_counts(d: Any, where: str) -> dict[int, int]:
    if not isinstance(d, Mapping):
        raise InputError(f"{where}: expected an object of level -> count, got {d!r}")
    out = {}
    for k, v in d.items():
        try:
            level = int(k)
        except (TypeError, ValueError):
            raise InputError(f"{where}: level {k!r} is not an integer") from None
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InputError(f"{where}[{k!r}] = {v!r}: expected a count >= 0")
        out[level] = v
    return out


def _size(stats: Mapping, where: str) -> tuple[int, int]:
    if "input_size" in stats:  # bench JSON
        try:
            w, h = (int(v) for v in str(stats["input_size"]).lower().split("x"))
        except ValueError:
            raise InputError(f"{where}: field 'input_size' = {stats['input_size']!r}: expected "
                             "WxH") from None
    else:
        cam = _field(_field(stats, "run", where), "camera", f"{where}: run")
        w = _int_field(cam, "width", f"{where}: run.camera")
        h = _int_field(cam, "height", f"{where}: run.camera")
    if w <= 0 or h <= 0:
        raise InputError(f"{where}: image size {w}x{h} must be positive")
    return w, h


@dataclass
class TrackingFrame:
    """The tracking workload of one frame: keypoints and core passes (evaluations) per level."""

    index: int
    keypoints: dict[int, int]
    evaluations: dict[int, int]
    iterations: dict[int, int] = field(default_factory=dict)


@dataclass
class TrackingWorkload:
    """Frames of tracking work at one image size (level 0 = ``width`` x ``height``)."""

    width: int
    height: int
    frames: list[TrackingFrame]
    #: how the per-level keypoint counts were obtained (measured, or estimated and how)
    keypoints_source: str = "measured"
    #: how the per-level evaluation counts were obtained
    evaluations_source: str = "measured"

    @classmethod
    def from_stats(cls, stats: Mapping, level_ratio: Any = Fraction(1, 4),
                   where: str = "stats") -> "TrackingWorkload":
        """From a ``stats.json`` of ``lsdflow run`` (frames with ``evaluations`` per level) or
        a ``lsdflow bench --what tracking`` JSON (medians only).

        stats.json gives the keypoints of the finest tracked level (SE3_TRACKING_MIN_LEVEL)
        only; a frame that has ``keypoints_per_level`` uses it, otherwise level l gets
        ``round(n_min * level_ratio ** (l - min_level))`` (default 1/4: each level has 1/4 of
        the pixels of the one above, thesis §2.4, p. 33, l. 2249). A bench JSON has no per-level
        evaluations: all its evaluations are put on the finest level (an upper bound).
        """
        ratio = parse_rate(level_ratio, "level_ratio")
        if ratio > 1:
            raise ParamError(f"level_ratio = {level_ratio!r}: must be <= 1")
        if not isinstance(stats, Mapping):
            raise InputError(f"{where}: expected a JSON object")
        w, h = _size(stats, where)
        lo = C.SE3_TRACKING_MIN_LEVEL
        est = f"estimated: level {lo} count x ({ratio}) per level up (thesis §2.4)"

        def levels_from(n_min: int, levels) -> dict[int, int]:
            return {l: int(round(n_min * ratio ** (l - lo))) for l in levels}

        if stats.get("what") == "tracking":  # bench JSON
            n = _int_field(stats, "keypoints_median", where)
            e = _int_field(stats, "evaluations_median", where)
            levels = range(lo, C.SE3_TRACKING_MAX_LEVEL)
            frame = TrackingFrame(0, levels_from(n, levels), {lo: e})
            return cls(w, h, [frame], est, "bench median, all on the finest level (upper bound)")
        frames_in = _field(stats, "frames", where)
        if not isinstance(frames_in, list):
            raise InputError(f"{where}: field 'frames' must be a list")
        frames, measured = [], True
        for i, fr in enumerate(frames_in):
            fw = f"{where}: frames[{i}]"
            ev = _level_counts(_field(fr, "evaluations", fw), f"{fw}.evaluations")
            if not any(ev.values()):
                continue  # the first frame, or a frame that was not tracked
            its = _level_counts(fr.get("iterations", {}), f"{fw}.iterations")
            if "keypoints_per_level" in fr:
                kp = _level_counts(fr["keypoints_per_level"], f"{fw}.keypoints_per_level")
                missing = [l for l, e in ev.items() if e and l not in kp]
                if missing:
                    raise InputError(f"{fw}.keypoints_per_level: no count for level {missing[0]}")
            else:
                measured = False
                kp = levels_from(_int_field(fr, "keypoints", fw), ev)
            frames.append(TrackingFrame(int(fr.get("index", i)), kp, ev, its))
        if not frames:
            raise InputError(f"{where}: no tracked frame (every frame has empty 'evaluations')")
        return cls(w, h, frames, "measured" if measured else est)


@dataclass
class MapUpdateLoad:
    """The mapping workload of one keyframe update."""

    index: int
    pixels: int
    scanned: int
    steps_total: int
    #: pixels per scan length: histogram[k] = pixels whose scan took k steps (k = 0: no scan)
    histogram: list[int] | None = None


@dataclass
class MappingWorkload:
    width: int
    height: int
    updates: list[MapUpdateLoad]
    #: "histogram" (exact per-pixel scan lengths) or how the scans were approximated
    scans_source: str = "histogram"

    @classmethod
    def from_stats(cls, stats: Mapping, where: str = "stats") -> "MappingWorkload":
        """From a ``stats.json`` (``map_updates`` of kind ``update``, with ``scanned``,
        ``scan_steps_total`` and the ``scan_steps_histogram``) or a ``lsdflow bench --what
        mapping`` JSON (one update of the median scanned count and the mean scan length)."""
        if not isinstance(stats, Mapping):
            raise InputError(f"{where}: expected a JSON object")
        w, h = _size(stats, where)
        p = w * h
        if stats.get("what") == "mapping":  # bench JSON
            scanned = _int_field(stats, "scanned_per_update_median", where)
            mean = _field(stats, "scan_steps_mean", where)
            if not isinstance(mean, (int, float)) or not math.isfinite(mean) or mean < 0:
                raise InputError(f"{where}: field 'scan_steps_mean' = {mean!r}: expected >= 0")
            u = MapUpdateLoad(0, p, scanned, int(round(scanned * mean)))
            return cls(w, h, [u], "bench medians: every scan of the mean length")
        ups = _field(stats, "map_updates", where)
        if not isinstance(ups, list):
            raise InputError(f"{where}: field 'map_updates' must be a list")
        out, exact = [], True
        for i, m in enumerate(ups):
            mw = f"{where}: map_updates[{i}]"
            if _field(m, "kind", mw) != "update":
                continue
            s = _field(m, "stats", mw)
            sw = f"{mw}.stats"
            scanned = _int_field(s, "scanned", sw)
            steps = _int_field(s, "scan_steps_total", sw)
            hist = s.get("scan_steps_histogram")
            if hist is not None:
                if not isinstance(hist, list) or not all(
                        isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in hist):
                    raise InputError(f"{sw}.scan_steps_histogram: expected a list of counts >= 0")
                if sum(hist) != p:
                    raise InputError(f"{sw}.scan_steps_histogram: counts sum to {sum(hist)}, "
                                     f"not the {w}x{h} = {p} pixels of the keyframe")
                hist = list(hist)
            else:
                exact = False
            out.append(MapUpdateLoad(int(m.get("frame_index", i)), p, scanned, steps, hist))
        if not out:
            raise InputError(f"{where}: no map update of kind 'update' in 'map_updates'")
        return cls(w, h, out, "histogram" if exact else "totals: every scan of the mean length")


# ---------------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------------
def _bottleneck(totals: Mapping[str, Any]) -> str:
    """Name of the stage with the largest total; ties joined with '+', in stage order."""
    top = max(totals.values())
    return "+".join(k for k, v in totals.items() if v == top)


def tracking_frame_cycles(frame: TrackingFrame, width: int, height: int,
                          dp: TrackingDesignPoint) -> dict:
    """Cycles of one frame, level by level (coarse to fine), and where they go."""
    rates = dp.stage_rates()
    levels, total = [], 0
    stage_totals = {k: 0 for k in rates}
    for level in sorted(frame.evaluations, reverse=True):
        e = frame.evaluations[level]
        if e == 0:
            continue
        if level not in frame.keypoints:
            raise InputError(f"frame {frame.index}: no keypoint count for level {level}")
        n = frame.keypoints[level]
        w, h = width >> level, height >> level
        stages = {k: _ceil(Fraction(n) / r) for k, r in rates.items()}
        steady = max(stages.values())
        pass_cycles = (steady + dp.pipeline_depth_cycles + dp.combine_cycles
                       + dp.call_overhead_cycles)
        cache = _ceil(Fraction(w * h * dp.pixel_bytes, dp.frame_cache_bytes_per_cycle))
        cycles = cache + e * pass_cycles
        for k in stages:
            stage_totals[k] += e * stages[k]
        levels.append({"level": level, "keypoints": n, "evaluations": e, "cache_cycles": cache,
                       "pass_cycles": pass_cycles, "cycles": cycles,
                       "bottleneck": _bottleneck(stages)})
        total += cycles
    return {"index": frame.index, "cycles": total, "ms": _ms(total, dp.clock_mhz),
            "bottleneck": _bottleneck(stage_totals) if levels else None, "levels": levels}


def _stats(values: list[float]) -> dict:
    v = sorted(values)
    n = len(v)

    def pct(q: float) -> float:  # linear interpolation, as numpy's default
        x = (n - 1) * q
        lo = int(math.floor(x))
        hi = min(lo + 1, n - 1)
        return v[lo] + (v[hi] - v[lo]) * (x - lo)

    return {"median": pct(0.5), "p95": pct(0.95), "p99": pct(0.99), "mean": sum(v) / n,
            "min": v[0], "max": v[-1]}


def predict_tracking(workload: TrackingWorkload, dp: TrackingDesignPoint) -> dict:
    """Predicted cycles and ms per frame of ``workload`` on design point ``dp``.

    Returns ``cycles``/``ms`` (median, p95, p99, mean, min, max over frames), ``fps`` (at the
    median), ``bottleneck`` (the stage that bounds most frames), ``utilisation`` (busy share of
    each stage over all passes, excluding fills and cache loads) and ``per_frame``.
    """
    rates = dp.stage_rates()
    per = [tracking_frame_cycles(f, workload.width, workload.height, dp) for f in workload.frames]
    busy = {k: 0 for k in rates}
    steady_sum = 0
    for f, p in zip(workload.frames, per):
        for lv in p["levels"]:
            stages = {k: _ceil(Fraction(lv["keypoints"]) / r) for k, r in rates.items()}
            s = max(stages.values())
            steady_sum += lv["evaluations"] * s
            for k in stages:
                busy[k] += lv["evaluations"] * stages[k]
    votes: dict[str, int] = {}
    for p in per:
        if p["bottleneck"]:
            votes[p["bottleneck"]] = votes.get(p["bottleneck"], 0) + 1
    ms = _stats([p["ms"] for p in per])
    return {
        "what": "tracking",
        "design_point": dp.as_json(),
        "stage_rates": {k: _fmt_rate(r) for k, r in rates.items()},
        "frames": len(per),
        "keypoints_source": workload.keypoints_source,
        "evaluations_source": workload.evaluations_source,
        "cycles": _stats([float(p["cycles"]) for p in per]),
        "ms": ms,
        "fps": 1e3 / ms["median"] if ms["median"] > 0 else None,
        "bottleneck": max(votes, key=votes.get) if votes else None,
        "utilisation": {k: (b / steady_sum if steady_sum else 0.0) for k, b in busy.items()},
        "per_frame": per,
    }


def mapping_update_cycles(u: MapUpdateLoad, width: int, dp: MappingDesignPoint) -> dict:
    """Cycles of one update: stage totals, the decoupled (deep FIFO) and coupled (no FIFO)
    predictions, and the fast part's headroom."""
    p = u.pixels
    i_pre, i_post = 1 / dp.slow_rate, 1 / dp.post_rate
    i_read = Fraction(dp.record_bytes, dp.read_port_bytes_per_cycle)
    i_write = Fraction(dp.record_bytes, dp.write_port_bytes_per_cycle)
    i_rest = max(i_pre, i_post, i_read, i_write)
    if u.histogram is not None:
        groups = [(k, c) for k, c in enumerate(u.histogram) if c]
    else:  # every scan of the mean length (an approximation, see scans_source)
        groups = [(0, p - u.scanned)]
        if u.scanned:
            groups.append((Fraction(u.steps_total, u.scanned), u.scanned))
    fast = Fraction(0)
    coupled = Fraction(0)
    for k, count in groups:
        if k == 0:
            c = Fraction(dp.skip_cycles)
        else:
            c = Fraction(dp.scan_setup_cycles + math.ceil(k / dp.fast_rate))
        fast += count * c
        coupled += count * max(i_rest, c)
    stages = {"pre": _ceil(p * i_pre), "fast": _ceil(fast), "post": _ceil(p * i_post),
              "read": _ceil(p * i_read), "write": _ceil(p * i_write)}
    steady = max(stages.values())
    fill_drain = dp.pipeline_depth_cycles + _ceil(dp.filter_latency_rows * width * i_post)
    overhead = dp.frame_caches_per_update * _ceil(
        Fraction(p * dp.pixel_bytes, dp.frame_cache_bytes_per_cycle)) + dp.call_overhead_cycles
    cycles = steady + fill_drain + overhead
    coupled_cycles = _ceil(coupled) + fill_drain + overhead
    slack = steady - stages["fast"]
    return {
        "index": u.index, "pixels": p, "scanned": u.scanned, "steps_total": u.steps_total,
        "stages": stages, "bottleneck": _bottleneck(stages),
        "fill_drain_cycles": fill_drain, "overhead_cycles": overhead,
        "cycles": cycles, "ms": _ms(cycles, dp.clock_mhz),
        "coupled_cycles": coupled_cycles, "coupled_ms": _ms(coupled_cycles, dp.clock_mhz),
        "fast_cycles_per_pixel": float(fast / p) if p else 0.0,
        # scan steps the update could add before the fast part bounds it (deep FIFOs)
        "fast_headroom_steps": int(math.floor(slack * dp.fast_rate)),
    }


def predict_mapping(workload: MappingWorkload, dp: MappingDesignPoint) -> dict:
    """Predicted cycles and ms per update of ``workload`` on design point ``dp``.

    ``cycles``/``ms``: with deep FIFOs (each part at its own rate); ``coupled_ms``: without
    FIFOs (the thesis's ceiling); ``target_ms``: the slow-part bound alone (what the thesis
    calls the target processing time); ``within_1ms_of_target``: share of updates whose
    prediction is within 1 ms of it, for both.
    """
    per = [mapping_update_cycles(u, workload.width, dp) for u in workload.updates]
    p0 = per[0]
    target_cycles = max(p0["stages"]["pre"], p0["stages"]["post"], p0["stages"]["read"],
                        p0["stages"]["write"]) + p0["fill_drain_cycles"] + p0["overhead_cycles"]
    target = _ms(target_cycles, dp.clock_mhz)
    votes: dict[str, int] = {}
    for p in per:
        votes[p["bottleneck"]] = votes.get(p["bottleneck"], 0) + 1
    ms = _stats([p["ms"] for p in per])
    return {
        "what": "mapping",
        "design_point": dp.as_json(),
        "rate_ratio": _fmt_rate(dp.fast_rate / dp.slow_rate),
        "updates": len(per),
        "scans_source": workload.scans_source,
        "fifo_assumption": "cycles/ms: FIFOs deep enough that the slow and fast parts run at "
                           "their own rates (max of the stage totals); coupled_ms: no FIFO, each "
                           "pixel takes the longest of its stage intervals (upper bound)",
        "target_ms": target,
        "cycles": _stats([float(p["cycles"]) for p in per]),
        "ms": ms,
        "coupled_ms": _stats([p["coupled_ms"] for p in per]),
        "updates_per_s": 1e3 / ms["median"] if ms["median"] > 0 else None,
        "bottleneck": max(votes, key=votes.get),
        "within_1ms_of_target": sum(abs(p["ms"] - target) <= 1.0 for p in per) / len(per),
        "coupled_within_1ms_of_target":
            sum(abs(p["coupled_ms"] - target) <= 1.0 for p in per) / len(per),
        "fast_cycles_per_pixel": _stats([p["fast_cycles_per_pixel"] for p in per]),
        "per_update": per,
    }


# ---------------------------------------------------------------------------------------------
# command line (wired into lsdflow.cli by the lead: see add_model_arguments / main_model)
# ---------------------------------------------------------------------------------------------
def _read_stats(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object")
    return data


def cmd_model(stats_path: str | Path, what: str = "both",
              tracking: Mapping[str, Any] | None = None,
              mapping: Mapping[str, Any] | None = None,
              level_ratio: Any = Fraction(1, 4)) -> dict:
    """Read ``stats_path`` and predict with the design points that ``tracking``/``mapping``
    override (field name -> value of :class:`TrackingDesignPoint`/:class:`MappingDesignPoint`;
    ``tracking["compute_rate"]`` sets all four compute stages). ``what``: tracking, mapping or
    both (both: each part present in the file)."""
    if what not in ("tracking", "mapping", "both"):
        raise ParamError(f"what = {what!r}: expected tracking, mapping or both")
    stats = _read_stats(stats_path)
    where = str(stats_path)
    out: dict[str, Any] = {"stats": where}

    def design(cls, values: Mapping[str, Any], label: str):
        values = dict(values or {})
        rate = values.pop("compute_rate", None) if cls is TrackingDesignPoint else None
        if rate is not None:  # per-stage values win over the common rate
            for k in _TRACK_RATES:
                values.setdefault(k, parse_rate(rate, "tracking compute_rate"))
        names = {f.name for f in fields(cls)}
        bad = sorted(set(values) - names)
        if bad:
            raise ParamError(f"{label} design point: unknown field {bad[0]!r}")
        return cls(**values)

    has_track = stats.get("what") == "tracking" or "frames" in stats
    has_map = stats.get("what") == "mapping" or bool(stats.get("map_updates"))
    if what in ("tracking", "both") and (has_track or what == "tracking"):
        wl = TrackingWorkload.from_stats(stats, level_ratio, where)
        out["tracking"] = predict_tracking(wl, design(TrackingDesignPoint, tracking, "tracking"))
    if what in ("mapping", "both") and (has_map or what == "mapping"):
        wl = MappingWorkload.from_stats(stats, where)
        out["mapping"] = predict_mapping(wl, design(MappingDesignPoint, mapping, "mapping"))
    if "tracking" not in out and "mapping" not in out:
        raise InputError(f"{where}: neither tracked frames nor map updates found")
    return out


def add_model_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``lsdflow model`` (kept here so that cli.py needs two lines)."""
    p.add_argument("stats", help="stats.json of lsdflow run/demo, or the JSON of lsdflow bench")
    p.add_argument("--what", choices=("tracking", "mapping", "both"), default="both")
    p.add_argument("--clock", type=float, metavar="MHZ",
                   help="clock of both cores (default: tracking 111, mapping 100)")
    p.add_argument("--track-clock", type=float, metavar="MHZ")
    p.add_argument("--track-rate", metavar="R",
                   help="keypoints/cycle of all four tracking compute stages (default 1/3)")
    p.add_argument("--track-stage", action="append", default=[], metavar="STAGE=R",
                   help="one stage's rate: project, interp, error or lsg (repeatable)")
    p.add_argument("--track-depth", type=int, metavar="CYCLES",
                   help="tracking pipeline fill+drain per pass (default 200, assumed)")
    p.add_argument("--track-overhead", type=int, metavar="CYCLES",
                   help="tracking per-pass overhead (default 0)")
    p.add_argument("--level-ratio", default="1/4", metavar="R",
                   help="keypoints of a level over those of the level below, when stats.json "
                        "has no per-level counts (default 1/4)")
    p.add_argument("--map-clock", type=float, metavar="MHZ")
    p.add_argument("--map-slow-rate", metavar="R", help="pixels/cycle of the slow part (1/5)")
    p.add_argument("--map-fast-rate", metavar="R", help="scan steps/cycle of the fast part (1)")
    p.add_argument("--map-post-rate", metavar="R", help="pixels/cycle after the fast part "
                                                        "(default: the slow rate)")
    p.add_argument("--map-scan-setup", type=int, metavar="CYCLES",
                   help="extra fast-part cycles per scanned pixel (default 0)")
    p.add_argument("--map-depth", type=int, metavar="CYCLES",
                   help="mapping pipeline fill+drain (default 200, assumed)")
    p.add_argument("--map-overhead", type=int, metavar="CYCLES",
                   help="mapping per-update overhead (default 0)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    return p


def _overrides(args) -> tuple[dict, dict]:
    t: dict[str, Any] = {}
    m: dict[str, Any] = {}
    if args.clock is not None:
        t["clock_mhz"] = m["clock_mhz"] = args.clock
    if args.track_clock is not None:
        t["clock_mhz"] = args.track_clock
    if args.map_clock is not None:
        m["clock_mhz"] = args.map_clock
    if args.track_rate is not None:
        t["compute_rate"] = args.track_rate
    for item in args.track_stage:
        stage, sep, rate = item.partition("=")
        if not sep or f"{stage}_rate" not in _TRACK_RATES:
            raise ParamError(f"--track-stage {item!r}: expected STAGE=R with STAGE one of "
                             "project, interp, error, lsg")
        t[f"{stage}_rate"] = rate
    for key, name, d in (("track_depth", "pipeline_depth_cycles", t),
                         ("track_overhead", "call_overhead_cycles", t),
                         ("map_slow_rate", "slow_rate", m), ("map_fast_rate", "fast_rate", m),
                         ("map_post_rate", "post_rate", m),
                         ("map_scan_setup", "scan_setup_cycles", m),
                         ("map_depth", "pipeline_depth_cycles", m),
                         ("map_overhead", "call_overhead_cycles", m)):
        v = getattr(args, key)
        if v is not None:
            d[name] = v
    return t, m


#: design-point fields (as ParamError names them) -> the flags of lsdflow model that set them
_FIELD_FLAGS = {
    "level_ratio": ("--level-ratio",),
    "tracking clock_mhz": ("--track-clock", "--clock"),
    "mapping clock_mhz": ("--map-clock", "--clock"),
    "tracking compute_rate": ("--track-rate",),
    "tracking pipeline_depth_cycles": ("--track-depth",),
    "tracking call_overhead_cycles": ("--track-overhead",),
    "mapping slow_rate": ("--map-slow-rate",),
    "mapping fast_rate": ("--map-fast-rate",),
    "mapping post_rate": ("--map-post-rate",),
    "mapping scan_setup_cycles": ("--map-scan-setup",),
    "mapping pipeline_depth_cycles": ("--map-depth",),
    "mapping call_overhead_cycles": ("--map-overhead",),
    **{f"tracking {stage}_rate": ("--track-stage", "--track-rate")
       for stage in ("project", "interp", "error", "lsg")},
}


def _flag_message(message: str, args) -> str:
    """``tracking clock_mhz = 0.0: ...`` -> ``--clock = 0.0: ...`` when a flag set that field (the
    first of its flags the user gave); other messages unchanged."""
    for field, flags in sorted(_FIELD_FLAGS.items(), key=lambda kv: -len(kv[0])):
        if message.startswith(field + " "):
            given = [f for f in flags if getattr(args, f[2:].replace("-", "_"), None) not in
                     (None, [])]
            if given:
                return given[0] + message[len(field):]
    return message


def format_result(result: dict) -> str:
    """A short human-readable summary of :func:`cmd_model`'s result."""
    lines = [f"model of {result['stats']}"]
    t = result.get("tracking")
    if t:
        dp = t["design_point"]
        rates = ", ".join(f"{k} {v}" for k, v in t["stage_rates"].items())
        lines += [f"tracking  {dp['clock_mhz']:g} MHz, keypoints/cycle: {rates}",
                  f"  frames {t['frames']}  ms median {t['ms']['median']:.3f}  p95 "
                  f"{t['ms']['p95']:.3f}  max {t['ms']['max']:.3f}  ({t['fps']:.1f} frames/s)",
                  f"  bottleneck {t['bottleneck']}  keypoints {t['keypoints_source']}"]
    m = result.get("mapping")
    if m:
        dp = m["design_point"]
        lines += [f"mapping   {dp['clock_mhz']:g} MHz, slow {dp['slow_rate']} px/cycle, fast "
                  f"{dp['fast_rate']} steps/cycle (ratio {m['rate_ratio']})",
                  f"  updates {m['updates']}  ms median {m['ms']['median']:.3f}  p95 "
                  f"{m['ms']['p95']:.3f}  max {m['ms']['max']:.3f}  target {m['target_ms']:.3f}"
                  f"  ({m['updates_per_s']:.1f} updates/s)",
                  f"  no-FIFO bound: median {m['coupled_ms']['median']:.3f}  max "
                  f"{m['coupled_ms']['max']:.3f}  within 1 ms of target: "
                  f"{100 * m['within_1ms_of_target']:.1f} % (no FIFO "
                  f"{100 * m['coupled_within_1ms_of_target']:.1f} %)",
                  f"  bottleneck {m['bottleneck']}  fast-part cycles/pixel median "
                  f"{m['fast_cycles_per_pixel']['median']:.3f}  scans {m['scans_source']}"]
    return "\n".join(lines)


def main_model(args) -> int:
    """Handler of ``lsdflow model`` (args from :func:`add_model_arguments`)."""
    t, m = _overrides(args)
    try:
        result = cmd_model(args.stats, args.what, t, m, args.level_ratio)
    except ParamError as exc:   # name the flag the user typed, not the design point's field
        raise ParamError(_flag_message(str(exc), args)) from None
    print(json.dumps(result) if args.json else format_result(result))
    return 0


def _standalone(argv: list[str] | None = None) -> int:
    """``python -m lsdflow.model STATS.json [...]``, until ``lsdflow model`` is wired in cli.py."""
    import sys

    from .errors import LsdflowError

    p = add_model_arguments(argparse.ArgumentParser(
        prog="lsdflow model", description="Predict FPGA cycles and ms per frame and per map "
        "update from a measured workload and a design point (thesis ch. 4-5)."))
    args = p.parse_args(argv)
    try:
        return main_model(args)
    except LsdflowError as exc:
        print(f"lsdflow: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(_standalone())
