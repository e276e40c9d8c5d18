"""lsdflow tune: the search space, the answer check, the cache, Ray mode, fingerprinted files.

Sweeps run on a tiny rendered sequence (160x128, a few frames) with the space narrowed to two or
three points and one timed pass, so that a test builds few programs. Nothing here asserts a
time: which point is fastest is forced where a test needs it (a monkeypatched timing).
"""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

pytest.importorskip("optuna")

from lsdflow import tune  # noqa: E402
from lsdflow.errors import InputError, ParamError  # noqa: E402
from lsdflow.fingerprint import FIELDS, cpu_info, fingerprint_id  # noqa: E402
from lsdflow.mapping import layout  # noqa: E402
from lsdflow.params import find_tuning, load_tuning, save_tuning  # noqa: E402
from lsdflow.tracking.params import TRACKING_PARAMS  # noqa: E402

W, H = 160, 128


@pytest.fixture(scope="module")
def tiny_seq(tmp_path_factory):
    from lsdflow.synth import render_sequence

    return render_sequence(tmp_path_factory.mktemp("tune") / "seq", frames=5, width=W, height=H)


def _config(seq, pipeline="tracking", **kw):
    cfg = {"pipeline": pipeline, "sequence": str(seq), "frames": 4, "repeats": 1,
           "check_items": 1, "device": None}
    cfg.update(kw)
    return cfg


@pytest.fixture(scope="module")
def worker(tiny_seq):
    return tune.SweepWorker(_config(tiny_seq))


#: three tracking points (TRACK_UNROLL 2, 4, 8), everything else held
THREE = {"TRACK_UNROLL": (2, 4, 8), "TRACK_BANKS": (8,), "TRACK_CU": (1,), "TRACK_GATHER": (0,),
         "TRACK_VARIANT": ("fused",)}


# ----------------------------------------------------------------------------- the space ----
@pytest.mark.parametrize("pipeline", ["tracking", "mapping", "sim3"])
@pytest.mark.parametrize("size", [(640, 480), (160, 128), (200, 120)])
def test_the_search_space_honours_every_constraint_of_the_tables(pipeline, size):
    w, h = size
    table = tune.table_of(pipeline)
    for precision in ("keep", "sweep"):
        swept, fixed = tune.search_space(pipeline, w, h, table.defaults(), precision)
        assert set(swept) | set(fixed) == set(table.params)
        points = tune.enumerate_space(pipeline, swept, fixed, w, h)
        keys = {tune.point_key(p) for p in points}
        assert points and len(keys) == len(points)
        for p in points:
            assert table.resolve(p) == p                      # ranges and the table's rules
            for rule in table.constraints:
                assert rule(p) is None
            if pipeline != "mapping":
                banks, unroll = (p[k] for k in table.params if k.endswith(("_BANKS", "_UNROLL")))
                assert banks % unroll == 0
            else:
                assert w % p["MAP_UNROLL"] == 0 and p["MAP_MAX_WIDTH"] >= w
                layout.bands(h, p["MAP_CU"])                  # raises if the bands are too thin
        fp = tune.FIXED_POINT[pipeline]
        assert (fp in swept) == (precision == "sweep")
        # the points are exactly the combinations that break no rule of the table or image
        names = list(swept)
        feasible = 0
        for combo in itertools.product(*(swept[n] for n in names)):
            v = dict(fixed, **dict(zip(names, combo)))
            if tune.check_point(pipeline, v, w, h) is None:
                feasible += 1
                assert tune.point_key(table.resolve(v)) in keys
        assert feasible == len(points)


def test_the_image_rules_agree_with_the_mapping_pipeline():
    """Points the space rejects for the image are those MappingPipeline refuses (before it
    builds anything)."""
    from lsdflow.camera import Camera
    from lsdflow.errors import InputError
    from lsdflow.mapping.params import MAPPING_PARAMS
    from lsdflow.mapping.pipeline import MappingPipeline
    from lsdflow.opencl import Runtime

    rt = Runtime()
    cam = Camera(200, 40, 100.0, 100.0, 99.5, 19.5)
    for v in ({"MAP_UNROLL": 16}, {"MAP_MAX_WIDTH": 160}, {"MAP_CU": 8}):
        values = MAPPING_PARAMS.resolve(v)
        assert tune.check_point("mapping", values, 200, 40) is not None
        with pytest.raises(InputError):
            MappingPipeline(rt, cam, values)


def test_space_options_are_checked():
    swept, fixed = tune.search_space("tracking", W, H, TRACKING_PARAMS.defaults(),
                                     restrict=tune.parse_space(["TRACK_UNROLL=4,8", "TRACK_CU=2"]))
    assert swept["TRACK_UNROLL"] == (4, 8) and fixed["TRACK_CU"] == 2
    with pytest.raises(ParamError, match="TRACK_UNROLL"):
        tune.search_space("tracking", W, H, TRACKING_PARAMS.defaults(),
                          restrict={"TRACK_UNROLL": ("3",)})
    with pytest.raises(ParamError, match="unknown"):
        tune.search_space("tracking", W, H, TRACKING_PARAMS.defaults(), restrict={"NOPE": (1,)})
    with pytest.raises(ParamError):
        tune.parse_space(["TRACK_UNROLL"])


# ------------------------------------------------------------------------ answer check ----
def test_a_point_that_breaks_the_answer_check_is_never_selected(worker, monkeypatch, tmp_path):
    """UNROLL 4 gives other flags than the anchor (its digest), UNROLL 2 a sum outside the
    reference's bound; both are made the fastest by far. Neither may be chosen."""
    real_outputs, real_run = tune.TrackingWorkload.outputs, tune.TrackingWorkload.run

    def outputs(self, handle, k):
        digest, raw = real_outputs(self, handle, k)
        unroll = handle[0].unroll
        if unroll == 4:
            digest = "0" + digest[1:] if digest[0] != "0" else "1" + digest[1:]
        if unroll == 2 and raw is not None:
            raw["sums"][0] = raw["sums"][0].copy()
            raw["sums"][0][3] += 1e-3 * abs(raw["sums"][0][3]) + 1.0
        return digest, raw

    def run(self, handle, k):
        ms = real_run(self, handle, k)
        return ms * 1e-3 if handle[0].unroll in (2, 4) else ms

    monkeypatch.setattr(tune.TrackingWorkload, "outputs", outputs)
    monkeypatch.setattr(tune.TrackingWorkload, "run", run)
    out = tune.run_sweep(_config(worker.info["sequence"]), [worker], budget=3, strategy="brute",
                         restrict=THREE, quiet=True)
    by_unroll = {p["params"]["TRACK_UNROLL"]: p for p in out["points"]}
    assert set(by_unroll) == {2, 4, 8}
    assert by_unroll[4]["status"] == "failed" and "differ from the anchor" in by_unroll[4]["check"]
    assert by_unroll[2]["status"] == "failed" and "from the reference" in by_unroll[2]["check"]
    assert by_unroll[8]["status"] == "ok" and by_unroll[8]["check"] == "passed"
    assert by_unroll[2]["ratio"] < by_unroll[8]["ratio"] > by_unroll[4]["ratio"]  # "fastest"
    assert out["best"]["params"]["TRACK_UNROLL"] == 8
    path = tune.write_tuning_file(out, path=tmp_path / "t.json")
    assert load_tuning(path, TRACKING_PARAMS)["TRACK_UNROLL"] == 8
    assert tune.select_best([by_unroll[2], by_unroll[4]]) is None


def test_the_anchor_itself_is_held_to_the_reference(worker):
    """The unpatched check: the baseline's outputs agree with the NumPy reference, and one
    flipped flag or a sum moved past the bound is caught."""
    tuner = worker.tuner
    anchor = tuner.anchor(int(tuner.baseline["TRACK_FIXED_POINT"]))
    assert anchor["check"] is None
    fp = bool(tuner.baseline["TRACK_FIXED_POINT"])
    raw = [{"flags": [f.copy() for f in r["flags"]], "sums": [s.copy() for s in r["sums"]]}
           for r in anchor["raw"]]
    raw[0]["flags"][0][0] ^= 2
    assert "flags differ" in tuner.w.check_against_reference(tuner.baseline, raw, fp, True)
    raw = [{"flags": r["flags"], "sums": [s.copy() for s in r["sums"]]} for r in anchor["raw"]]
    raw[0]["sums"][-1][0] *= 1.01
    assert "from the reference" in tuner.w.check_against_reference(tuner.baseline, raw, fp, True)


# ------------------------------------------------------------------------------- resume ----
def test_a_resumed_sweep_does_not_redo_finished_points(worker, tmp_path, capsys):
    calls = []

    class Counting:
        def describe(self):
            return worker.describe()

        def evaluate(self, params):
            calls.append(tune.point_key(params))
            return worker.evaluate(params)

    paths = tune.SweepPaths.of(tmp_path / "sweep.json")
    cfg = _config(worker.info["sequence"])
    first = tune.run_sweep(cfg, [Counting()], budget=2, strategy="brute", paths=paths,
                           restrict=THREE, quiet=True)
    assert len(calls) == 2 and len(paths.cache.read_text().splitlines()) == 2
    done = set(calls)
    calls.clear()
    again = tune.run_sweep(cfg, [Counting()], budget=3, strategy="brute", paths=paths,
                           resume=True, restrict=THREE, quiet=True)
    assert len(calls) == 1 and calls[0] not in done
    assert sorted(p["cached"] for p in again["points"]) == [False, True, True]
    assert {tune.point_key(p["params"]) for p in again["points"] if p["cached"]} == done
    assert [p["params"] for p in first["points"]] == [p["params"] for p in again["points"]][:2]
    # the results files: JSON with points and best, CSV with a row per point, the PNG
    data = json.loads(paths.json.read_text())
    assert len(data["points"]) == 3 and data["best"] is not None
    assert len(paths.csv.read_text().splitlines()) == 4 and paths.png.stat().st_size > 0
    from lsdflow.cli import main

    assert main(["tune", "--show", str(paths.json)]) == 0
    shown = capsys.readouterr().out
    assert "best:" in shown and shown.count("UNROLL=") == 4  # three rows and the best


# ---------------------------------------------------------------------------------- Ray ----
def test_ray_mode_and_in_process_mode_give_the_same_results(worker, tiny_seq):
    ray = pytest.importorskip("ray")
    cfg = _config(tiny_seq)
    two = dict(THREE, TRACK_UNROLL=(4, 8))
    local = tune.run_sweep(cfg, [worker], budget=2, strategy="brute", restrict=two, quiet=True)
    from lsdflow.fingerprint import ray_resource

    # a "mixed cluster" of one node: it offers this device's resource and another kind's
    mine = ray_resource(worker.info["fingerprint"])
    ray.init(num_cpus=2, resources={mine: 1, "lsdflow-device-0000000000": 1},
             include_dashboard=False, log_to_driver=False)
    try:
        with pytest.raises(InputError, match="no node of the cluster offers"):
            tune.ray_workers("local", dict(cfg, fingerprint_resource="lsdflow-device-ffffffffff"))
        actors, ray = tune.ray_workers("local", cfg)        # pinned to `mine`
        remote = tune.run_sweep(cfg, [tune._RemoteWorker(a) for a in actors], budget=2,
                                strategy="brute", restrict=two, quiet=True, get=ray.get)
    finally:
        ray.shutdown()

    def table(out):
        return [(p["params"], p["status"], p["check"], p["fingerprint_id"]) for p in out["points"]]

    assert table(remote) == table(local)
    assert remote["fingerprint_id"] == local["fingerprint_id"]
    assert all(p["median_ms"] > 0 for p in remote["points"])


# --------------------------------------------------------------- fingerprinted files ----
def test_cpu_info_reads_the_first_processor(tmp_path):
    f = tmp_path / "cpuinfo"
    f.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 23\nmodel\t\t: 49\n"
                 "model name\t: AMD EPYC 7B12\n\nprocessor\t: 1\nvendor_id\t: Other\n")
    assert cpu_info(f) == {"cpu_vendor": "AuthenticAMD", "cpu_family": "23", "cpu_model": "49",
                           "cpu_model_name": "AMD EPYC 7B12"}


def test_find_tuning_tells_cpus_apart_that_share_a_device_name(tmp_path):
    dev = "Portable Computing Language / pthread-AMD EPYC"
    zen2 = {k: "" for k in FIELDS} | {"platform": "Portable Computing Language",
                                       "device": "pthread-AMD EPYC", "cpu_family": "23",
                                       "cpu_model": "49"}
    zen3 = dict(zen2, cpu_family="25", cpu_model="1")
    assert fingerprint_id(zen2) != fingerprint_id(zen3)
    p = TRACKING_PARAMS.defaults()
    (tmp_path / "general.json").write_text(json.dumps({
        "format": "lsdflow-tuning", "version": 1, "pipeline": "tracking",
        "device": "Portable Computing Language / pthread", "params": {}}))
    save_tuning(tmp_path / "zen3.json", TRACKING_PARAMS, dict(p, TRACK_CU=1), dev,
                fingerprint=zen3, size=(640, 480))
    save_tuning(tmp_path / "zen3-small.json", TRACKING_PARAMS, dict(p, TRACK_CU=3), dev,
                fingerprint=zen3, size="160x128")
    find = lambda fp, size: find_tuning(TRACKING_PARAMS, tmp_path, dev, fp, size).name  # noqa: E731
    assert find(zen3, (640, 480)) == "zen3.json"
    assert find(zen3, (160, 128)) == "zen3-small.json"
    assert find(zen3, (320, 240)) == "general.json"      # no file for that size
    assert find(zen2, (640, 480)) == "general.json"      # another CPU generation
    assert find(None, None) == "general.json"            # callers that know neither
    assert load_tuning(tmp_path / "zen3.json", TRACKING_PARAMS)["TRACK_CU"] == 1


def test_bench_names_the_tuning_file_it_used(tiny_seq, tmp_path, monkeypatch, capsys):
    from lsdflow import resources
    from lsdflow.cli import main
    from lsdflow.fingerprint import device_fingerprint
    from lsdflow.opencl import Runtime

    rt = Runtime("basic")
    fp = device_fingerprint(rt.device)
    values = dict(TRACKING_PARAMS.defaults(), TRACK_CU=1, TRACK_UNROLL=8, TRACK_BANKS=8)
    save_tuning(tmp_path / "tuned.json", TRACKING_PARAMS, values, rt.name, fingerprint=fp,
                size=(W, H))
    save_tuning(tmp_path / "other-cpu.json", TRACKING_PARAMS, dict(values, TRACK_CU=3), rt.name,
                fingerprint=dict(fp, cpu_model="999"), size=(W, H))
    monkeypatch.setattr(resources, "tuning_dir", lambda: tmp_path)
    args = ["bench", "--what", "tracking", str(tiny_seq), "--frames", "2", "--reference-frames",
            "0", "--device", "basic", "--json"]
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["tuning_file"] == str(tmp_path / "tuned.json")
    assert res["params"] == values
    (tmp_path / "tuned.json").unlink()
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["tuning_file"] is None and res["params"]["TRACK_CU"] != 3


def test_mapping_workload_converts_the_caches_exactly(tiny_seq):
    """A fixed-point candidate runs the float capture's very updates: Q8.8 = 256 x grey level."""
    w = tune.SweepWorker(_config(tiny_seq, "mapping", frames=3, check_items=2))
    wl = w.tuner.w
    u = wl.updates[0]
    fp = bool(w.tuner.baseline["MAP_FIXED_POINT"])
    same, other = wl.caches(0, fp), wl.caches(0, not fp)
    assert np.array_equal(same[0], u.kf_cache) and np.array_equal(same[1], u.ref_cache)
    fixed, flt = (other, same) if not fp else (same, other)
    assert fixed[0].dtype == np.uint16 and flt[0].dtype == np.float32
    assert np.array_equal(fixed[0].astype(np.float64), flt[0].astype(np.float64) * 256.0)
    res = w.evaluate(w.tuner.baseline)
    assert res["status"] == "ok" and res["check"] == "passed", res
    # the other precision: held to the reference run in that precision (its own anchor), and its
    # distance from the float reference measured
    w.tuner.want_accuracy = True
    other = w.evaluate(dict(w.tuner.baseline, MAP_FIXED_POINT=int(not fp)))
    assert other["status"] == "ok" and other["check"] == "passed", other
    assert set(w.tuner._anchors) == {0, 1}
    acc = other["accuracy"] if not fp else res["accuracy"]
    assert acc is not None and 0 < acc["idepth_rel_err_median"] < 0.01


def test_sim3_points_are_held_to_the_reference_bit_for_bit(tiny_seq):
    """The Sim(3) reference reproduces the banked sums of any layout: a point's per-compute-unit
    sums on the check items are compared with it byte for byte, so one changed bit fails."""
    w = tune.SweepWorker(_config(tiny_seq, "sim3", frames=4, check_items=1))
    assert w.info["workload"]["pairs"] >= 1
    point = dict(w.tuner.baseline, SIM3_CU=1, SIM3_UNROLL=4, SIM3_BANKS=8,
                 SIM3_VARIANT="fused")
    res = w.evaluate(point)
    assert res["status"] == "ok" and res["check"] == "passed", res
    wl = w.tuner.w
    pipe = wl.prepare(point)
    _, raw = wl.outputs(pipe, 0)
    assert wl.check_against_reference(point, [raw], bool(point["SIM3_FIXED_POINT"])) is None
    raw["per_cu"][0] = raw["per_cu"][0].copy()
    raw["per_cu"][0].view(np.uint32)[0, 0] ^= 1                # one bit of one sum
    assert "sums differ" in wl.check_against_reference(point, [raw],
                                                       bool(point["SIM3_FIXED_POINT"]))


def test_the_command_writes_results_and_a_tuning_file(tiny_seq, tmp_path, capsys):
    from lsdflow.cli import main

    out, tf = tmp_path / "r" / "sweep.json", tmp_path / "best.json"
    args = ["tune", "tracking", str(tiny_seq), "--frames", "3", "--budget", "1", "--repeats", "1",
            "--strategy", "random", "--space", "TRACK_UNROLL=8", "--space", "TRACK_BANKS=8",
            "--space", "TRACK_CU=1", "--space", "TRACK_GATHER=0", "--space",
            "TRACK_VARIANT=fused", "--out", str(out), "--tuning-out", str(tf), "--quiet"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "best:" in text and str(tf) in text
    data = json.loads(out.read_text())
    assert data["tuning_file"] == str(tf) and len(data["points"]) == 1
    saved = json.loads(tf.read_text())
    assert saved["image_size"] == f"{W}x{H}" and saved["fingerprint"]["device"]
    assert load_tuning(tf, TRACKING_PARAMS) == data["best"]["params"]
    for bad, what in ((["tune", "tracking", "--budget", "0"], "--budget"),
                      (["tune", "--show", str(tmp_path / "none.json")], "does not exist"),
                      (["tune"], "name a pipeline"),
                      (["tune", "tracking", "--space", "TRACK_UNROLL=3"], "TRACK_UNROLL")):
        assert main(bad) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("lsdflow: error:") and what in err and "\n" not in err
