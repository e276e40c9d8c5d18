"""The ``lsdflow`` command line (also ``python -m lsdflow``).

Commands: ``run``, ``demo``, ``synth``, ``bench``, ``devices``, ``params``. Errors the user can
fix (missing or malformed input, unknown device, bad parameter) print one line
``lsdflow: error: ...`` and exit with status 2, without a traceback and without leaving partial
output files behind.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from .errors import InputError, LsdflowError


def _add_device_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", metavar="SPEC",
                   help="OpenCL device: P:D indices (see `lsdflow devices`) or a name substring "
                        "such as pthread, basic or nvidia (default: $PYOPENCL_CTX, else PoCL)")
    p.add_argument("--tuning", metavar="FILE",
                   help="tuning-result file for the tracking core (default: the file in tuning/ "
                        "whose device matches)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="override one tracking parameter (repeatable), e.g. TRACK_CU=1")
    p.add_argument("--map-tuning", metavar="FILE",
                   help="tuning-result file for the mapping core (default: the file in tuning/ "
                        "whose device matches)")
    p.add_argument("--map-param", action="append", default=[], metavar="NAME=VALUE",
                   help="override one mapping parameter (repeatable), e.g. MAP_CU=2")


def _add_sequence_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calib", metavar="FILE", help="camera calibration file (LSD-SLAM / DSO format)")
    p.add_argument("--camera", choices=("tum1", "tum2", "tum3"), help="TUM Freiburg camera preset")
    p.add_argument("--max-frames", type=int, metavar="N", help="process at most N frames")
    p.add_argument("--groundtruth", metavar="FILE",
                   help="ground truth for any layout: TUM, EuRoC CSV or KITTI form, detected from "
                        "the content (replaces the sequence's own)")
    p.add_argument("--fps", type=float, metavar="F",
                   help="frame rate of a layout without timestamps (image folder without "
                        "times.txt, video whose container has none)")
    p.add_argument("--no-photometric", dest="photometric", action="store_false",
                   help="ignore a TUM-mono photometric calibration (pcalib.txt, vignette.png)")
    p.add_argument("--resize", choices=("crop", "scale"), default="crop",
                   help="an image size the 5-level pyramid cannot divide (not a multiple of 16) is "
                        "cropped to the largest one inside (default) or scaled to the nearest one, "
                        "with the camera adjusted")


class UsageError(InputError):
    """A command line argparse refuses (unknown option, a value of the wrong type)."""


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (main prints ``lsdflow: error: ...``, exit 2) instead
    of the usage text and a second line; the sub-command parsers are of this class too."""

    def error(self, message: str):
        raise UsageError(f"{message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    ap = _Parser(prog="lsdflow", description=(
        "Semi-dense direct monocular SLAM (LSD-SLAM family) as OpenCL dataflow kernels."))
    ap.add_argument("--version", action="version", version=f"lsdflow {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("run", help="run on a camera sequence (TUM RGB-D, TUM mono, EuRoC, KITTI, image folder, video)")
    p.add_argument("sequence", type=Path, help="sequence folder (layout detected from its files) or video file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--pose-source", choices=("track", "groundtruth"), default="track",
                   help="track: full monocular SLAM (default); groundtruth: map with the sequence's "
                        "ground-truth poses (metric map, isolates mapping from tracking)")
    p.add_argument("--depth-source", choices=("mapping", "dataset"), default="mapping",
                   help="mapping: keyframe depth from the mapping core (default); dataset: from the "
                        "sequence's depth images (tracking only, metric)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random depth initialisation")
    _add_sequence_args(p)
    _add_device_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--realtime", action="store_true",
                   help="real-time mode: frames paced at the sequence's rate, late frames dropped "
                        "or not mapped, the back end in its own thread (default: deterministic "
                        "lock-step, tracking waits for mapping)")
    p.add_argument("--no-backend", action="store_true",
                   help="visual odometry only: no pose graph, loop closure or relocalisation")
    p.add_argument("--affine", choices=("off", "gain", "gain-offset"), default="gain",
                   help="brightness model of each frame against its keyframe, in tracking and "
                        "the stereo match, for exposure changes: gain (default), gain-offset "
                        "(DSO-style a I + b) or off (LSD-SLAM's brightness constancy) "
                        "(docs/photometric.md)")
    v = p.add_mutually_exclusive_group()
    v.add_argument("--viewer", action="store_true",
                   help="watch the run live in the rerun viewer (spawned; needs "
                        "pip install \"lsdflow[viewer]\"): frame, keyframe inverse depth, "
                        "trajectory, point cloud, loop edges")
    v.add_argument("--viewer-save", metavar="FILE.rrd",
                   help="the same as --viewer, written to a rerun recording FILE.rrd (outside "
                        "--out) instead of a window: for machines without a display; open it "
                        "with `rerun FILE.rrd`")

    p = sub.add_parser("demo", help="render a small synthetic sequence and run monocular SLAM on it")
    p.add_argument("--out", type=Path, default=Path("lsdflow-demo"), metavar="DIR",
                   help="output folder (default: ./lsdflow-demo)")
    p.add_argument("--frames", type=int, default=121,
                   help="frames to render (default 121: one lap of a loop, 320x240 at 15 frames/s)")
    p.add_argument("--depth-source", choices=("mapping", "dataset"), default="mapping",
                   help="mapping: full monocular SLAM (default); dataset: tracking on rendered depth")
    _add_device_args(p)

    p = sub.add_parser("synth", help="render a synthetic sequence in TUM RGB-D layout")
    p.add_argument("outdir", type=Path)
    from . import synth as S
    from .synth import MOTIONS
    p.add_argument("--frames", type=int, default=60,
                   help=f"frames to render (1 to {S.MAX_FRAMES}; default 60)")
    p.add_argument("--motion", choices=MOTIONS, default="xyz")
    p.add_argument("--seed", type=int, default=0, help="scene and noise seed (>= 0; default 0)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                   help=f"pixel noise (grey levels, 0 to {S.MAX_NOISE_SIGMA:g}; default 0)")
    p.add_argument("--size", default="640x480", metavar="WxH",
                   help=f"image size, each side a multiple of 16 from {S.MIN_SIDE} to {S.MAX_SIDE} "
                        "(default 640x480)")
    p.add_argument("--exposure-jitter", type=float, default=0.0, metavar="G",
                   help="per-frame gain exp(N(0, G)) and offset N(0, 4G) grey levels, written to "
                        f"exposure.txt (0 to {S.MAX_EXPOSURE_JITTER:g}; default 0: off)")
    p.add_argument("--blur", type=int, default=1, metavar="N",
                   help=f"motion blur: mean of N renders over each frame interval (1 to {S.MAX_BLUR}; "
                        "default 1: off)")
    p.add_argument("--overwrite", action="store_true")

    p = sub.add_parser("bench", help="benchmark a core and print numbers")
    p.add_argument("--what", choices=("tracking", "mapping", "system"), required=True,
                   help="system: the whole SLAM system, lock-step and real time (default "
                        "sequence: a rendered 640x480 loop)")
    p.add_argument("sequence", type=Path, nargs="?",
                   help="sequence folder with depth and ground truth (default: a rendered 640x480 "
                        "synthetic one)")
    p.add_argument("--frames", type=int, default=30, help="frames to time (default 30)")
    p.add_argument("--reference-frames", type=int, default=5,
                   help="frames also run through the NumPy reference (default 5)")
    p.add_argument("--repeats", type=_at_least_one, default=5, metavar="R",
                   help="mapping: run each timed update R times on its inputs and report "
                        "percentiles of the per-update medians (default 5; 1: the single pass)")
    p.add_argument("--compare", action="append", default=[], metavar="LABEL=[NAME=VALUE,...][@DIR]",
                   help="mapping: also run the captured updates on this variant of the mapping "
                        "parameters (and of the kernel tree DIR, laid out like kernels/), "
                        "interleaved with the other variants; repeatable, the first is the "
                        "baseline, e.g. --compare base= --compare g1=MAP_GATHER=1")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_sequence_args(p)
    _add_device_args(p)

    from .evalbatch import add_parser as _add_eval
    from .tune import add_parser as _add_tune

    _add_tune(sub)
    _add_eval(sub, _add_sequence_args, _add_device_args)

    sub.add_parser("devices", help="list OpenCL devices")
    p = sub.add_parser("params", help="print the tunable parameters")
    p.add_argument("--what", choices=("tracking", "mapping", "sim3"), default="tracking")

    from .model import add_model_arguments
    add_model_arguments(sub.add_parser(
        "model", help="predict FPGA cycles and ms per frame / update of a run's workload on a "
                      "design point (thesis ch. 4-5)"))
    return ap


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _resolve_params(table, tuning, overrides, device_name: str, option: str = "--param",
                    rt=None, size=None, used: dict | None = None) -> dict:
    """Table defaults <- tuning file <- NAME=VALUE overrides.

    The tuning file is ``tuning`` if given, else the project file in tuning/ for this table's
    pipeline whose device matches the device in use (none: the table defaults); with ``rt`` and
    ``size`` ((width, height)) files keyed by a device fingerprint and an image size (written by
    ``lsdflow tune``) take part too. ``used[pipeline]`` is set to the file used (or None)."""
    from .params import resolve_params
    from .resources import tuning_dir

    fp = None
    if rt is not None:
        from .fingerprint import device_fingerprint

        fp = device_fingerprint(rt.device)
    return resolve_params(table, tuning, overrides, device_name, option, fp, size, tuning_dir(),
                          used)


def tracking_params(args, device_name: str, **where) -> dict:
    """``where``: ``rt``, ``size``, ``used`` of :func:`_resolve_params`."""
    from .tracking.params import TRACKING_PARAMS

    return _resolve_params(TRACKING_PARAMS, getattr(args, "tuning", None), getattr(args, "param", []),
                           device_name, **where)


def mapping_params(args, device_name: str, **where) -> dict:
    from .mapping.params import MAPPING_PARAMS

    return _resolve_params(MAPPING_PARAMS, getattr(args, "map_tuning", None),
                           getattr(args, "map_param", []), device_name, "--map-param", **where)


def _open(args):
    from .datasets import open_sequence, reader_options

    return open_sequence(args.sequence, max_frames=args.max_frames, **reader_options(args))


def cmd_run(args, sequence=None, quiet: bool | None = None) -> dict:
    from .datasets.groundtruth import groundtruth_matrices
    from .opencl import default_runtime
    from .outputs import write_outputs
    from .progress import Progress
    from .system import build_system
    from .io import check_output_dir

    viewer_save = getattr(args, "viewer_save", None)
    want_viewer = bool(getattr(args, "viewer", False)) or viewer_save is not None
    if want_viewer:  # before any work; with the viewer off rerun is never imported
        from .viewer import check_save_path, require_rerun

        require_rerun("--viewer-save" if viewer_save is not None else "--viewer")
    check_output_dir(args.out)  # the raw text: Path("") would be the current folder
    if viewer_save is not None:
        check_save_path(viewer_save, args.out)
    depth_source = getattr(args, "depth_source", "mapping")
    pose_source = getattr(args, "pose_source", "track")
    if depth_source == "dataset" and pose_source != "track":
        raise InputError("--depth-source dataset tracks every frame on depth images; it cannot be "
                         "combined with --pose-source groundtruth")
    seq = sequence if sequence is not None else _open(args)
    if len(seq) == 0:
        raise InputError(f"{args.sequence}: the sequence has no frames")
    if getattr(seq, "has_groundtruth", False):
        seq.groundtruth()  # parse the ground truth now: a malformed line fails before tracking
    gt = None
    if pose_source == "groundtruth":
        if not getattr(seq, "has_groundtruth", False):
            raise InputError(f"{args.sequence}: --pose-source groundtruth needs ground truth "
                             "(groundtruth.txt, the layout's own, or --groundtruth FILE)")
        gt = groundtruth_matrices(seq, seq.groundtruth_source)
    rt = default_runtime(args.device, "tracking" if depth_source == "dataset" else "mapping")
    size = (seq.camera.width, seq.camera.height)
    tparams = tracking_params(args, rt.name, rt=rt, size=size)
    quiet = args.quiet if quiet is None else quiet
    cam = {k: getattr(seq.camera, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}
    info = {"sequence": str(getattr(args, "sequence", "")), "device": rt.name,
            "depth_source": depth_source, "pose_source": pose_source, "tracking_params": tparams,
            "camera": cam}
    mparams = None
    if depth_source == "mapping":
        mparams = mapping_params(args, rt.name, rt=rt, size=size)
        from .mapping.params import fit_to_camera

        mparams = fit_to_camera(mparams, seq.camera.width, getattr(args, "map_param", []))
        info["mapping_params"] = mparams
        info["seed"] = getattr(args, "seed", 0)
    from .threads import run_lockstep, run_realtime

    realtime = bool(getattr(args, "realtime", False))
    backend = not getattr(args, "no_backend", False)
    affine = str(getattr(args, "affine", "gain"))
    info.update(mode="realtime" if realtime else "lockstep", backend=backend, affine=affine)
    system = build_system(rt, seq.camera, pose_source, depth_source, tracking_params=tparams,
                          mapping_params=mparams, groundtruth=gt, seed=getattr(args, "seed", 0),
                          backend=backend, threaded=realtime, affine=affine)
    bar = Progress(len(seq), "slam" if depth_source == "mapping" else "tracking", enabled=not quiet)

    def progress(n, rec):
        bar.update(n, f"kf {rec.keyframe_id} {rec.track_ms:5.1f} ms" + (" LOST" if rec.lost else ""))

    viewer = None
    if want_viewer:
        from .viewer import RerunViewer

        viewer = RerunViewer(seq.camera, save=viewer_save, spawn=viewer_save is None,
                             threaded=realtime)  # real time: tracking must not wait for it
    try:
        timing = (run_realtime if realtime else run_lockstep)(system, seq, progress=progress,
                                                              observer=viewer)
        bar.close()
        info["run_timing"] = timing.as_json()
        if viewer is not None:
            viewer.flush()
            info["viewer"] = viewer.summary()
        result = write_outputs(args.out, system, seq, info, timing.wall_s)
    except BaseException:
        if viewer is not None:
            viewer.close(ok=False)  # no half-written recording
        raise
    if viewer is not None:
        viewer.close(ok=True)
    return result


#: the demo's sequence: the rendered 'loop' motion at 320x240, 15 frames/s; one lap is
#: DEMO_LAP_FRAMES frames (fewer frames: part of the lap, the loop cannot close)
DEMO_SIZE = (320, 240)
DEMO_FPS = 15.0
DEMO_LAP_FRAMES = 121


def _demo_loop_line(result: dict, frames: int) -> str:
    """Whether the demo's loop closed: loop edges accepted and the start-end gap."""
    s = result["summary"]
    tr = result.get("eval", {}).get("trajectory") or {}
    if frames < DEMO_LAP_FRAMES:
        return (f"loop: not complete ({frames} of {DEMO_LAP_FRAMES} frames of the lap), "
                f"{s.get('loop_edges', 0)} loop edges")
    gap = s.get("start_end_gap")
    scale = tr.get("ate_scale", 1.0) if isinstance(tr, dict) else 1.0
    closed = s.get("loop_edges", 0) > 0 and s.get("loop_to_first", False)
    gap_txt = f", start-end gap {gap * scale * 1000:.1f} mm after optimisation" if gap is not None else ""
    return (f"loop closed: {'yes' if closed else 'no'} ({s.get('loop_edges', 0)} loop edges of "
            f"{s.get('edges_tried', 0)} tested{gap_txt}; the camera returns to its start)")


def cmd_demo(args) -> int:
    from .datasets import open_sequence
    from .synth import CLI_FLAGS, check_render_options, render_sequence

    check_render_options(frames=args.frames, motion="loop", width=DEMO_SIZE[0],
                         height=DEMO_SIZE[1], fps=DEMO_FPS, names=CLI_FLAGS)
    seq_dir = args.out / "sequence"
    if not (seq_dir / "rgb.txt").is_file():
        print(f"rendering {args.frames} synthetic frames into {seq_dir} ...", file=sys.stderr)
        render_sequence(seq_dir, frames=args.frames, motion="loop", seed=0, width=DEMO_SIZE[0],
                        height=DEMO_SIZE[1], fps=DEMO_FPS, overwrite=True)
    seq = open_sequence(seq_dir)
    run_args = argparse.Namespace(sequence=seq_dir, out=args.out / "run", device=args.device,
                                  tuning=args.tuning, param=args.param, map_tuning=args.map_tuning,
                                  map_param=args.map_param, depth_source=args.depth_source,
                                  pose_source="track", seed=0, quiet=False)
    result = cmd_run(run_args, sequence=seq)
    s = result["summary"]
    ev = result.get("eval", {})
    mode = "monocular SLAM" if args.depth_source == "mapping" else "tracking on dataset depth"
    print(f"lsdflow demo ({mode}): {s['frames']} frames, {s['keyframes']} keyframes, "
          f"{s['fps']:.1f} frames/s end to end, tracking median {s.get('track_ms_median', 0):.2f} ms/frame")
    tr = ev.get("trajectory", {})
    if "ate_rmse" in tr:
        print(f"ATE RMSE {tr['ate_rmse'] * 1000:.2f} mm ({tr.get('align', 'se3').upper()}-aligned, "
              f"{tr['n_gt_matched']} poses), RPE {tr['rpe_trans_rmse_per_s'] * 1000:.2f} mm/s, "
              f"{tr['rpe_rot_rmse_per_s']:.3f} deg/s")
    depth = ev.get("depth", {}).get("overall", {})
    if depth.get("evaluated_pixels"):
        print(f"depth: {depth['keyframes']} keyframes, {100 * depth['coverage_mean']:.0f} % of pixels "
              f"estimated, relative inverse-depth error median {100 * depth['rel_err_median']:.1f} %, "
              f"90th percentile {100 * depth['rel_err_p90']:.1f} % (scale-aligned per keyframe); "
              f"mapping median {s.get('map_ms', {}).get('median', 0):.1f} ms/update")
    print(_demo_loop_line(result, s["frames"]))
    print(f"outputs in {args.out / 'run'}")
    return 0


def cmd_synth(args) -> int:
    from .progress import Progress
    from .synth import CLI_FLAGS, check_output_folder, check_render_options, render_sequence

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size expects WxH, e.g. 640x480, got {args.size!r}") from None
    check_render_options(frames=args.frames, motion=args.motion, seed=args.seed, width=w, height=h,
                         noise_sigma=args.noise, exposure_jitter=args.exposure_jitter,
                         blur=args.blur, names=CLI_FLAGS)
    check_output_folder(args.outdir, args.overwrite, name="the output folder")
    bar = Progress(args.frames, "rendering")
    path = render_sequence(args.outdir, frames=args.frames, motion=args.motion, seed=args.seed,
                           width=w, height=h, noise_sigma=args.noise,
                           progress=lambda i, n: bar.update(i), overwrite=args.overwrite,
                           exposure_jitter=args.exposure_jitter, blur=args.blur)
    print(path)
    return 0


def _bench_size(args) -> tuple[int, int]:
    """The input size of a bench run (for the tuning files keyed by image size)."""
    if args.sequence is None:
        return (640, 480)  # the rendered default sequence (bench.default_bench_sequence)
    seq = _open(args)
    return (seq.camera.width, seq.camera.height)


def cmd_bench(args) -> int:
    from .bench import bench_mapping, bench_tracking
    from .errors import ParamError
    from .opencl import default_runtime

    if args.compare and args.what != "mapping":
        raise ParamError("--compare is for --what mapping")
    if args.frames < 1:
        raise ParamError(f"--frames must be at least 1, got {args.frames}")
    if args.reference_frames < 0:
        raise ParamError(f"--reference-frames must be at least 0, got {args.reference_frames}")

    rt = default_runtime(args.device, "mapping" if args.what == "system" else args.what)
    used: dict = {}
    where = {"rt": rt, "size": _bench_size(args), "used": used}
    if args.what == "system":
        from .bench_system import bench_system

        result = bench_system(args, rt, tracking_params(args, rt.name, **where),
                              mapping_params(args, rt.name, **where))
    elif args.what == "tracking":
        result = bench_tracking(args, rt, tracking_params(args, rt.name, **where))
    else:
        result = bench_mapping(args, rt, tracking_params(args, rt.name, **where),
                               mapping_params(args, rt.name, **where))
    result["tuning_file"] = used.get(args.what)  # the file the measured core's parameters came from
    result["tuning_files"] = used
    if args.json:
        from .io import dumps

        print(dumps(result))
    else:
        compared = result.pop("compare", None)
        for k, v in result.items():
            print(f"{k:24s} {v}")
        if compared:
            base = compared[0]["ms_sum_of_min"]
            print(f"compare ({args.repeats} interleaved passes; sum over the updates of each one's "
                  "minimum, median and max of the per-update medians):")
            for c in compared:
                same = "identical" if c["identical_to_first"] else \
                    f"DIFFERS from {compared[0]['label']} (update {c['first_differing_update']})"
                print(f"  {c['label']:12s} {c['ms_sum_of_min']:9.1f} ms "
                      f"{100 * (c['ms_sum_of_min'] / base - 1):+6.1f} %  median "
                      f"{c['ms_median_of_medians']:6.2f}  max {c['ms_max_of_medians']:6.2f}  {same}")
    return 0


def cmd_devices(args) -> int:
    from .opencl import list_devices

    devs = list_devices()
    if not devs:
        print("no OpenCL devices found (pip install pyopencl[pocl] provides PoCL)")
    for d in devs:
        print(d)
    return 0


def cmd_params(args) -> int:
    from .mapping.params import MAPPING_PARAMS
    from .sim3.params import SIM3_PARAMS
    from .tracking.params import TRACKING_PARAMS

    tables = {"tracking": TRACKING_PARAMS, "mapping": MAPPING_PARAMS, "sim3": SIM3_PARAMS}
    print(tables[args.what].markdown())
    return 0


def cmd_model(args) -> int:
    from .model import main_model

    return main_model(args)


def run_summary_lines(result: dict) -> list[str]:
    """The short summary ``lsdflow run`` ends with: frames tracked, keyframes, speed, and the
    trajectory and depth errors where eval.json has them (else why not)."""
    s = result["summary"]
    ev = result.get("eval", {})
    tracked = s["frames"] - s.get("lost_frames", 0)
    lines = [f"{tracked}/{s['frames']} frames tracked, {s['keyframes']} keyframes, "
             f"{s['fps']:.1f} frames/s end to end"
             + (f", tracking median {s['track_ms_median']:.2f} ms/frame" if "track_ms_median" in s else "")]
    tr = ev.get("trajectory", {})
    if "ate_rmse" in tr:
        lines.append(f"ATE RMSE {tr['ate_rmse'] * 1000:.2f} mm ({tr.get('align', 'se3').upper()}-aligned, "
                     f"{tr['n_gt_matched']} poses)")
    elif "missing" in tr:
        lines.append(f"ATE: none ({tr['missing']})")
    depth = ev.get("depth", {}).get("overall", {})
    if depth.get("evaluated_pixels"):
        lines.append(f"depth: {100 * depth['coverage_mean']:.0f} % of pixels estimated, relative "
                     f"inverse-depth error median {100 * depth['rel_err_median']:.1f} %")
    return lines


def print_run_summary(result: dict, out) -> int:
    for line in run_summary_lines(result):
        print(line)
    print(f"outputs in {out} (eval.json, stats.json)")
    return 0


def _tune(args) -> int:
    from .tune import cmd_tune

    return cmd_tune(args)


def _eval(args) -> int:
    from .evalbatch import cmd_eval

    return cmd_eval(args, cmd_run)


def _one_line(message: str) -> str:
    """A message on one line: continuation lines (e.g. a device listing) joined with spaces."""
    return " ".join(part.strip() for part in message.splitlines() if part.strip())


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(f"lsdflow: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    handlers = {"run": lambda a: print_run_summary(cmd_run(a), a.out), "demo": cmd_demo, "synth": cmd_synth,
                "bench": cmd_bench, "devices": cmd_devices, "params": cmd_params,
                "model": cmd_model, "tune": _tune, "eval": _eval}
    try:
        return handlers[args.command](args)
    except LsdflowError as exc:
        print(f"lsdflow: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lsdflow: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (``lsdflow bench --json | head``): stop quietly, as
        # command-line tools do; stdout is pointed at devnull so the interpreter's final flush
        # does not raise again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
