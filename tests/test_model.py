"""The analytic FPGA design-point model (lsdflow.model): hand-computed points, the thesis's own
arithmetic, monotonicity, parsing of stats.json / bench JSON, and bad input. Pure Python, no
OpenCL device."""
from __future__ import annotations

import argparse
import json
import random
from fractions import Fraction

import pytest

from lsdflow.errors import InputError, ParamError
from lsdflow.model import (MappingDesignPoint, MappingWorkload, MapUpdateLoad, TrackingDesignPoint,
                           TrackingFrame, TrackingWorkload, add_model_arguments, cmd_model,
                           main_model, mapping_update_cycles, parse_rate, predict_mapping,
                           predict_tracking, tracking_frame_cycles)

W, H, P = 640, 480, 640 * 480


# --------------------------------------------------------------------------------------------
# tracking: one hand-computed design point
# --------------------------------------------------------------------------------------------
def test_tracking_hand_computed_design_point():
    # Design point: 1/3 keypoint per cycle in all four compute stages, inputs 2/3 and 1
    # keypoint per cycle (12 B and 8 B per keypoint over 8 B/cycle ports), pipeline depth
    # D = 200, combine 30, per-pass overhead 10, cache fill 8 B/cycle of 1-byte pixels, 100 MHz.
    # One pass over N keypoints: 3 N + 200 + 30 + 10 = 3 N + 240 cycles (compute-bound: 1/3 < 2/3).
    # Frame 640x480, levels 1..4 (320x240, 160x120, 80x60, 40x30):
    #   level 4: N = 468,   E = 1: cache 1200/8 = 150,  pass 1404 + 240 = 1644,
    #            150 + 1 * 1644 = 1794
    #   level 3: N = 1875,  E = 2: cache 4800/8 = 600,  pass 5625 + 240 = 5865,
    #            600 + 2 * 5865 = 12330
    #   level 2: N = 7500,  E = 3: cache 19200/8 = 2400, pass 22500 + 240 = 22740,
    #            2400 + 3 * 22740 = 70620
    #   level 1: N = 30000, E = 4: cache 76800/8 = 9600, pass 90000 + 240 = 90240,
    #            9600 + 4 * 90240 = 370560
    #   frame: 1794 + 12330 + 70620 + 370560 = 455304 cycles; / 100 MHz = 4.55304 ms.
    dp = TrackingDesignPoint(clock_mhz=100.0, pipeline_depth_cycles=200, combine_cycles=30,
                             call_overhead_cycles=10).with_compute_rate("1/3")
    frame = TrackingFrame(7, {1: 30000, 2: 7500, 3: 1875, 4: 468}, {4: 1, 3: 2, 2: 3, 1: 4})
    r = tracking_frame_cycles(frame, W, H, dp)
    assert [lv["cycles"] for lv in r["levels"]] == [1794, 12330, 70620, 370560]
    assert [lv["pass_cycles"] for lv in r["levels"]] == [1644, 5865, 22740, 90240]
    assert [lv["cache_cycles"] for lv in r["levels"]] == [150, 600, 2400, 9600]
    assert r["cycles"] == 455304
    assert r["ms"] == pytest.approx(4.55304, rel=1e-12)
    assert r["bottleneck"] == "project+interp+error+lsg"

    pred = predict_tracking(TrackingWorkload(W, H, [frame]), dp)
    assert pred["cycles"]["median"] == 455304
    assert pred["fps"] == pytest.approx(1e3 / 4.55304)


def test_tracking_fractional_rate_rounds_each_pass_up():
    # 7 keypoints at 2/5 keypoint/cycle: ceil(7 * 5/2) = ceil(17.5) = 18 cycles; input0 at 2/3
    # needs ceil(10.5) = 11, so the compute stages bound it. Depth 0, combine 0, no overhead,
    # 8x8 image at level 1 -> 4x4 = 16 pixels -> cache 2 cycles. 2 + 3 * 18 = 56 cycles.
    dp = TrackingDesignPoint(pipeline_depth_cycles=0, combine_cycles=0).with_compute_rate("2/5")
    r = tracking_frame_cycles(TrackingFrame(0, {1: 7}, {1: 3}), 8, 8, dp)
    assert r["cycles"] == 56


def test_tracking_input_bound_reproduces_thesis_underutilisation():
    # Thesis §4.3.2 (p. 118, l. 6627-6631): the inputs provide 2 keypoints per 3 cycles, so a
    # 1 keypoint/cycle pipeline "would be approximately 33% underutilized".
    dp = TrackingDesignPoint().with_compute_rate(1)
    assert dp.stage_rates()["input0"] == Fraction(2, 3)
    wl = TrackingWorkload(W, H, [TrackingFrame(0, {1: 30000}, {1: 5})])
    pred = predict_tracking(wl, dp)
    assert pred["bottleneck"] == "input0"
    assert pred["utilisation"]["project"] == pytest.approx(2 / 3, abs=1e-4)
    assert pred["utilisation"]["input0"] == 1.0


def test_tracking_skips_levels_without_evaluations():
    dp = TrackingDesignPoint()
    r = tracking_frame_cycles(TrackingFrame(0, {1: 100, 4: 5}, {4: 0, 1: 1}), W, H, dp)
    assert [lv["level"] for lv in r["levels"]] == [1]


# --------------------------------------------------------------------------------------------
# mapping: hand-computed update and the thesis's §5.3.4 arithmetic
# --------------------------------------------------------------------------------------------
def _hist(width: int, height: int, scans: dict[int, int]) -> list[int]:
    h = [0] * 41
    for k, c in scans.items():
        h[k] += c
    h[0] = width * height - sum(scans.values())
    return h


def test_mapping_hand_computed_update():
    # Thesis defaults: slow part 1/5 pixel/cycle (before and after the fast part), fast part 1
    # step/cycle, a pixel without scan 1 cycle, scan setup 0, 24-byte records over 8 B/cycle
    # ports (3 cycles/pixel), depth 200, 4 filter rows, one 640x480 frame cache at 8 B/cycle.
    # 1000 pixels scan 11 steps, 500 scan 40 steps, 305700 none:
    #   pre = post = 307200 * 5 = 1536000; fast = 305700 + 11000 + 20000 = 336700;
    #   read = write = 307200 * 3 = 921600  -> steady 1536000 (pre+post)
    #   fill/drain = 200 + 4 * 640 * 5 = 13000; overhead = 307200 / 8 = 38400
    #   cycles = 1536000 + 13000 + 38400 = 1587400 -> 15.874 ms at 100 MHz
    #   no FIFO: 305700 * max(5, 1) + 1000 * 11 + 500 * 40 = 1559500 + 13000 + 38400 = 1610900
    #   headroom: 1536000 - 336700 = 1199300 more scan steps before the fast part bounds it
    u = MapUpdateLoad(3, P, 1500, 31000, _hist(W, H, {11: 1000, 40: 500}))
    r = mapping_update_cycles(u, W, MappingDesignPoint())
    assert r["stages"] == {"pre": 1536000, "fast": 336700, "post": 1536000, "read": 921600,
                           "write": 921600}
    assert r["fill_drain_cycles"] == 13000 and r["overhead_cycles"] == 38400
    assert r["cycles"] == 1587400
    assert r["ms"] == pytest.approx(15.874, rel=1e-12)
    assert r["coupled_cycles"] == 1610900
    assert r["fast_headroom_steps"] == 1199300
    assert r["bottleneck"] == "pre+post"


def test_mapping_thesis_row_arithmetic():
    # Thesis §5.3.4 (p. 146, l. 8151-8155): a 640-pixel row with 25 % of the points scanned for
    # 11 steps and the other 75 % skipped in one cycle takes 160 * 11 + 480 = 2240 cycles, 3.5
    # cycles per point, below the 5 cycles of the slow part.
    u = MapUpdateLoad(0, 640, 160, 1760, _hist(640, 1, {11: 160}))
    r = mapping_update_cycles(u, 640, MappingDesignPoint())
    assert r["stages"]["fast"] == 2240
    assert r["fast_cycles_per_pixel"] == 3.5
    assert r["stages"]["pre"] == 3200 and r["bottleneck"] == "pre+post"


def test_mapping_fast_bound_and_totals_approximation():
    # Every pixel scanned for 8 steps at 1 step/cycle: fast = 8 P > pre = 5 P.
    u = MapUpdateLoad(0, P, P, 8 * P, _hist(W, H, {8: P}))
    r = mapping_update_cycles(u, W, MappingDesignPoint())
    assert r["bottleneck"] == "fast" and r["stages"]["fast"] == 8 * P
    assert r["fast_headroom_steps"] == 0
    # without the histogram: every scan of the mean length (exact here, all scans equal)
    r2 = mapping_update_cycles(MapUpdateLoad(0, P, P, 8 * P, None), W, MappingDesignPoint())
    assert r2["cycles"] == r["cycles"] and r2["coupled_cycles"] == r["coupled_cycles"]
    # two fast lanes: ceil(8 / 2) = 4 cycles per scan -> back to the slow bound
    r3 = mapping_update_cycles(u, W, MappingDesignPoint(fast_rate=2))
    assert r3["stages"]["fast"] == 4 * P and r3["bottleneck"] == "pre+post"


def test_predict_mapping_target_and_within_share():
    light = MapUpdateLoad(1, P, 1000, 11000, _hist(W, H, {11: 1000}))
    heavy = MapUpdateLoad(2, P, P // 2, 20 * (P // 2), _hist(W, H, {20: P // 2}))
    pred = predict_mapping(MappingWorkload(W, H, [light, heavy]), MappingDesignPoint())
    assert pred["target_ms"] == pytest.approx(15.874)
    assert pred["within_1ms_of_target"] == 0.5
    assert pred["per_update"][1]["bottleneck"] == "fast"
    assert pred["rate_ratio"] == "5"


# --------------------------------------------------------------------------------------------
# monotonicity: more lanes (a higher rate) is never slower; no FIFO is never faster
# --------------------------------------------------------------------------------------------
def _random_frames(rng: random.Random, n: int) -> list[TrackingFrame]:
    out = []
    for i in range(n):
        n1 = rng.randrange(0, 60000)
        kp = {l: n1 >> (2 * (l - 1)) for l in range(1, 5)}
        ev = {l: rng.randrange(0, 12) for l in range(1, 5)}
        out.append(TrackingFrame(i, kp, ev))
    return out


RATES = [Fraction(1, 5), Fraction(1, 4), Fraction(1, 3), Fraction(2, 5), Fraction(1, 2), 1, 2]


def test_tracking_monotone_in_every_rate_and_clock():
    wl = TrackingWorkload(W, H, _random_frames(random.Random(0), 6))
    for stage in ("project_rate", "interp_rate", "error_rate", "lsg_rate"):
        prev = None
        for r in RATES:
            c = predict_tracking(wl, TrackingDesignPoint(**{stage: r}))["cycles"]["max"]
            assert prev is None or c <= prev, (stage, r)
            prev = c
    prev = None
    for r in RATES:
        dp = TrackingDesignPoint().with_compute_rate(r)
        ms = [f["ms"] for f in predict_tracking(wl, dp)["per_frame"]]
        assert prev is None or all(a <= b for a, b in zip(ms, prev))
        prev = ms
    slow = predict_tracking(wl, TrackingDesignPoint(clock_mhz=100))["ms"]["max"]
    fast = predict_tracking(wl, TrackingDesignPoint(clock_mhz=200))["ms"]["max"]
    assert fast == pytest.approx(slow / 2)


def test_mapping_monotone_in_rates_and_coupled_bound():
    rng = random.Random(1)
    ups = []
    for i in range(8):
        scans = {k: rng.randrange(0, 20000) for k in rng.sample(range(1, 41), 6)}
        ups.append(MapUpdateLoad(i, P, sum(scans.values()),
                                 sum(k * c for k, c in scans.items()), _hist(W, H, scans)))
    wl = MappingWorkload(W, H, ups)
    for name in ("slow_rate", "fast_rate", "post_rate"):
        prev = None
        for r in RATES:
            per = predict_mapping(wl, MappingDesignPoint(**{name: r}))["per_update"]
            cyc = [(p["cycles"], p["coupled_cycles"]) for p in per]
            assert all(p["coupled_cycles"] >= p["cycles"] for p in per)
            assert prev is None or all(a[0] <= b[0] and a[1] <= b[1] for a, b in zip(cyc, prev)), \
                (name, r)
            prev = cyc


# --------------------------------------------------------------------------------------------
# from_stats
# --------------------------------------------------------------------------------------------
def _small_stats() -> dict:
    w, h = 64, 48
    return {
        "run": {"camera": {"width": w, "height": h, "fx": 50.0, "fy": 50.0, "cx": 31.5,
                           "cy": 23.5}},
        "frames": [
            {"index": 0, "iterations": {}, "evaluations": {}, "keypoints": 900},
            {"index": 1, "iterations": {"2": 1, "1": 2}, "evaluations": {"2": 2, "1": 3},
             "keypoints": 800},
            {"index": 2, "iterations": {"1": 1}, "evaluations": {"1": 2}, "keypoints": 700,
             "keypoints_per_level": {"1": 700, "2": 190}},
        ],
        "map_updates": [
            {"kind": "init", "frame_index": 0, "stats": {"scanned": 0, "scan_steps_total": 0}},
            {"kind": "update", "frame_index": 1,
             "stats": {"scanned": 30, "scan_steps_total": 250,
                       "scan_steps_histogram": _hist(w, h, {5: 20, 15: 10})}},
            {"kind": "update", "frame_index": 2, "stats": {"scanned": 4, "scan_steps_total": 40}},
        ],
    }


def test_tracking_from_stats():
    wl = TrackingWorkload.from_stats(_small_stats())
    assert (wl.width, wl.height) == (64, 48)
    assert [f.index for f in wl.frames] == [1, 2]          # the untracked frame 0 is left out
    assert wl.frames[0].keypoints == {2: 200, 1: 800}      # 800 * 1/4 on level 2 (estimated)
    assert wl.frames[0].evaluations == {2: 2, 1: 3}
    assert wl.frames[1].keypoints == {1: 700, 2: 190}      # measured per level
    assert wl.keypoints_source.startswith("estimated")
    wl2 = TrackingWorkload.from_stats(_small_stats(), level_ratio="0.3")
    assert wl2.frames[0].keypoints[2] == 240
    # frame 1: level 2: 64x48 >> 2 = 16x12 -> cache 24 cycles, pass 600 + 230; level 1: 32x24
    # -> cache 96, pass 2400 + 230: 24 + 2 * 830 + 96 + 3 * 2630 = 9670 cycles
    pred = predict_tracking(wl, TrackingDesignPoint())
    assert pred["per_frame"][0]["cycles"] == 9670


def test_mapping_from_stats():
    wl = MappingWorkload.from_stats(_small_stats())
    assert [u.index for u in wl.updates] == [1, 2]
    assert wl.updates[0].histogram[5] == 20 and wl.updates[1].histogram is None
    assert wl.scans_source.startswith("totals")
    assert wl.updates[0].pixels == 64 * 48


def test_from_bench_json():
    tb = {"what": "tracking", "input_size": "640x480", "keypoints_median": 30000.0,
          "evaluations_median": 18.0}
    wl = TrackingWorkload.from_stats(tb)
    assert wl.frames[0].evaluations == {1: 18} and wl.frames[0].keypoints[1] == 30000
    assert "upper bound" in wl.evaluations_source
    mb = {"what": "mapping", "input_size": "640x480", "scanned_per_update_median": 20000.0,
          "scan_steps_mean": 6.5}
    u = MappingWorkload.from_stats(mb).updates[0]
    assert (u.pixels, u.scanned, u.steps_total, u.histogram) == (P, 20000, 130000, None)


def test_cmd_model_and_cli_handler(tmp_path, capsys):
    path = tmp_path / "stats.json"
    path.write_text(json.dumps(_small_stats()))
    r = cmd_model(path, tracking={"compute_rate": "1/2", "lsg_rate": "1/4"},
                  mapping={"clock_mhz": 125.0})
    assert r["tracking"]["stage_rates"]["project"] == "1/2"
    assert r["tracking"]["stage_rates"]["lsg"] == "1/4"      # a stage's own value wins
    assert r["tracking"]["bottleneck"] == "lsg"
    assert r["mapping"]["design_point"]["clock_mhz"] == 125.0
    p = add_model_arguments(argparse.ArgumentParser())
    args = p.parse_args([str(path), "--what", "mapping", "--map-slow-rate", "1/10", "--json"])
    assert main_model(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert "tracking" not in out and out["mapping"]["design_point"]["slow_rate"] == "1/10"
    args = p.parse_args([str(path), "--clock", "50", "--track-stage", "interp=1/2"])
    assert main_model(args) == 0
    text = capsys.readouterr().out
    assert "tracking  50 MHz" in text and "interp 1/2" in text and "mapping   50 MHz" in text


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, message", [
    ({"clock_mhz": 0}, "tracking clock_mhz = 0: must be a number > 0"),
    ({"clock_mhz": float("nan")}, "tracking clock_mhz"),
    ({"project_rate": -1}, "tracking project_rate = -1: a rate must be > 0"),
    ({"lsg_rate": "0"}, "tracking lsg_rate = '0': a rate must be > 0"),
    ({"interp_rate": "fast"}, "tracking interp_rate = 'fast': expected a rate"),
    ({"pipeline_depth_cycles": -5}, "tracking pipeline_depth_cycles = -5: must be an integer"),
    ({"keypoint_bytes_per_port": ()}, "at least one input port"),
])
def test_bad_tracking_design_point(kwargs, message):
    with pytest.raises(ParamError, match=message.replace("(", r"\(")):
        TrackingDesignPoint(**kwargs)


@pytest.mark.parametrize("kwargs, message", [
    ({"clock_mhz": -100}, "mapping clock_mhz = -100: must be a number > 0"),
    ({"slow_rate": Fraction(-1, 5)}, "mapping slow_rate = Fraction\\(-1, 5\\): a rate must be > 0"),
    ({"fast_rate": "1/0"}, "mapping fast_rate = '1/0': expected a rate"),
    ({"skip_cycles": 1.5}, "mapping skip_cycles = 1.5: must be an integer"),
    ({"read_port_bytes_per_cycle": 0}, "mapping read_port_bytes_per_cycle = 0"),
])
def test_bad_mapping_design_point(kwargs, message):
    with pytest.raises(ParamError, match=message):
        MappingDesignPoint(**kwargs)


def test_parse_rate():
    assert parse_rate("1/3", "r") == Fraction(1, 3)
    assert parse_rate(0.25, "r") == Fraction(1, 4)
    assert parse_rate(" 2 ", "r") == 2
    for bad in (True, None, "inf", float("inf"), "1/-0"):
        with pytest.raises(ParamError):
            parse_rate(bad, "r")


def test_bad_stats(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        cmd_model(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="bad.json: not JSON"):
        cmd_model(bad)
    s = _small_stats()
    del s["run"]["camera"]["width"]
    with pytest.raises(InputError, match="run.camera: missing field 'width'"):
        TrackingWorkload.from_stats(s)
    s = _small_stats()
    s["map_updates"][1]["stats"]["scan_steps_histogram"][0] += 1
    with pytest.raises(InputError, match=r"counts sum to 3073, not the 64x48 = 3072 pixels"):
        MappingWorkload.from_stats(s)
    s = _small_stats()
    s["frames"][1]["evaluations"] = {"one": 2}
    with pytest.raises(InputError, match=r"frames\[1\].evaluations: level 'one'"):
        TrackingWorkload.from_stats(s)
    with pytest.raises(ParamError, match="level_ratio"):
        TrackingWorkload.from_stats(_small_stats(), level_ratio=2)
    with pytest.raises(ParamError, match="unknown field 'clock'"):
        p = tmp_path / "s.json"
        p.write_text(json.dumps(_small_stats()))
        cmd_model(p, mapping={"clock": 1})
    p = add_model_arguments(argparse.ArgumentParser())
    with pytest.raises(ParamError, match="--track-stage 'proj=1/2'"):
        main_model(p.parse_args([str(tmp_path / "s.json"), "--track-stage", "proj=1/2"]))


@pytest.mark.parametrize("flags, message", [
    (["--clock", "0"], "--clock = 0.0: must be a number > 0"),
    (["--track-clock", "-3"], "--track-clock = -3.0: must be a number > 0"),
    (["--map-clock", "nan"], "--map-clock = nan: must be a number > 0"),
    (["--track-rate", "0"], "--track-rate = '0': a rate must be > 0"),
    (["--track-stage", "lsg=fast"], "--track-stage = 'fast': expected a rate"),
    (["--map-slow-rate=-1/5"], "--map-slow-rate = '-1/5': a rate must be > 0"),
    (["--track-depth", "-5"], "--track-depth = -5: must be an integer >= 0"),
    (["--map-overhead", "-1"], "--map-overhead = -1: must be an integer >= 0"),
    (["--level-ratio", "2"], "--level-ratio = '2': must be <= 1"),
])
def test_bad_flags_are_named_as_typed(tmp_path, flags, message):
    """lsdflow model's errors name the command-line flag, not the design point's field."""
    path = tmp_path / "stats.json"
    path.write_text(json.dumps(_small_stats()))
    args = add_model_arguments(argparse.ArgumentParser()).parse_args([str(path), *flags])
    with pytest.raises(ParamError) as exc:
        main_model(args)
    assert str(exc.value).startswith(message), str(exc.value)
