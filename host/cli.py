"""The ``lsdflow`` command line (also ``python -m host``).

Commands: ``run``, ``demo``, ``synth``, ``bench``, ``devices``, ``params``. Errors the user can
fix (missing or malformed input, unknown device, bad parameter) print one line
``lsdflow: error: ...`` and exit with status 2, without a traceback and without leaving partial
output files behind.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .errors import InputError, LsdflowError


def _add_device_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", metavar="SPEC",
                   help="OpenCL device: P:D indices (see `lsdflow devices`) or a name substring "
                        "such as pthread, basic or nvidia (default: $PYOPENCL_CTX, else PoCL)")
    p.add_argument("--tuning", metavar="FILE",
                   help="tuning-result file for the tracking core (default: tuning/tracking.json)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="override one tracking parameter (repeatable), e.g. TRACK_CU=1")


def _add_sequence_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calib", metavar="FILE", help="camera calibration file (LSD-SLAM / DSO format)")
    p.add_argument("--camera", choices=("tum1", "tum2", "tum3"), help="TUM Freiburg camera preset")
    p.add_argument("--max-frames", type=int, metavar="N", help="process at most N frames")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lsdflow", description=(
        "Semi-dense direct monocular SLAM (LSD-SLAM family) as OpenCL dataflow kernels."))
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("run", help="run on a camera sequence (TUM RGB-D layout)")
    p.add_argument("sequence", type=Path, help="sequence folder (rgb.txt, rgb/, depth.txt, ...)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--depth-source", choices=("dataset",), default="dataset",
                   help="where keyframe depth comes from: the sequence's depth images")
    _add_sequence_args(p)
    _add_device_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("demo", help="render a small synthetic sequence and run on it")
    p.add_argument("--out", type=Path, default=Path("lsdflow-demo"), metavar="DIR",
                   help="output folder (default: ./lsdflow-demo)")
    p.add_argument("--frames", type=int, default=60, help="frames to render (default 60)")
    _add_device_args(p)

    p = sub.add_parser("synth", help="render a synthetic sequence in TUM RGB-D layout")
    p.add_argument("outdir", type=Path)
    p.add_argument("--frames", type=int, default=60)
    from .synth import MOTIONS
    p.add_argument("--motion", choices=MOTIONS, default="xyz")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="pixel noise (grey levels)")
    p.add_argument("--size", default="640x480", metavar="WxH")
    p.add_argument("--overwrite", action="store_true")

    p = sub.add_parser("bench", help="benchmark a core and print numbers")
    p.add_argument("--what", choices=("tracking",), required=True)
    p.add_argument("sequence", type=Path, nargs="?",
                   help="sequence folder with depth (default: a rendered 640x480 synthetic one)")
    p.add_argument("--frames", type=int, default=30, help="frames to time (default 30)")
    p.add_argument("--reference-frames", type=int, default=5,
                   help="frames also run through the NumPy reference (default 5)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_sequence_args(p)
    _add_device_args(p)

    sub.add_parser("devices", help="list OpenCL devices")
    p = sub.add_parser("params", help="print the tunable parameters")
    p.add_argument("--what", choices=("tracking",), default="tracking")
    return ap


def tracking_params(args, device_name: str) -> dict:
    """Table defaults <- tuning file <- --param overrides.

    The tuning file is ``--tuning FILE`` if given, else the project file in tuning/ whose device
    matches the device in use (none: the table defaults)."""
    from . import TUNING_DIR
    from .params import find_tuning, load_tuning, parse_overrides
    from .tracking.params import TRACKING_PARAMS

    values = TRACKING_PARAMS.defaults()
    tuning = getattr(args, "tuning", None)
    if tuning is None and TUNING_DIR.is_dir():
        tuning = find_tuning(TRACKING_PARAMS, TUNING_DIR, device_name)
    if tuning is not None:
        values = load_tuning(tuning, TRACKING_PARAMS)
    values.update(parse_overrides(getattr(args, "param", []), TRACKING_PARAMS))
    return TRACKING_PARAMS.resolve(values, source="parameters")


def _open(args):
    from .datasets import open_sequence

    return open_sequence(args.sequence, calib=args.calib, camera=args.camera,
                         max_frames=args.max_frames)


def cmd_run(args, sequence=None, quiet: bool | None = None) -> dict:
    from .opencl import default_runtime
    from .progress import Progress
    from .system import DepthSourceSystem, write_outputs

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    seq = sequence if sequence is not None else _open(args)
    if len(seq) == 0:
        raise InputError(f"{args.sequence}: the sequence has no frames")
    if getattr(seq, "has_groundtruth", False):
        seq.groundtruth()  # parse groundtruth.txt now: a malformed line fails before tracking
    rt = default_runtime(args.device)
    params = tracking_params(args, rt.name)
    system = DepthSourceSystem(rt, seq.camera, params)
    quiet = args.quiet if quiet is None else quiet
    bar = Progress(len(seq), "tracking", enabled=not quiet)
    t0 = time.perf_counter()
    for i in range(len(seq)):
        rec = system.process(seq[i])
        bar.update(i + 1, f"kf {rec.keyframe_id} {rec.track_ms:5.1f} ms" + (" LOST" if rec.lost else ""))
    bar.close()
    wall = time.perf_counter() - t0
    info = {"sequence": str(getattr(args, "sequence", "")), "device": rt.name,
            "depth_source": "dataset", "tracking_params": params,
            "camera": {k: getattr(seq.camera, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}}
    return write_outputs(args.out, system.records, seq, info, wall)


def cmd_demo(args) -> int:
    from .datasets import open_sequence
    from .synth import render_sequence

    seq_dir = args.out / "sequence"
    if not (seq_dir / "rgb.txt").is_file():
        print(f"rendering {args.frames} synthetic frames into {seq_dir} ...", file=sys.stderr)
        render_sequence(seq_dir, frames=args.frames, motion="xyz", seed=0, overwrite=True)
    seq = open_sequence(seq_dir)
    run_args = argparse.Namespace(sequence=seq_dir, out=args.out / "run", device=args.device,
                                  tuning=args.tuning, param=args.param, quiet=False)
    result = cmd_run(run_args, sequence=seq)
    s = result["summary"]
    ev = result.get("eval", {})
    print(f"lsdflow demo: {s['frames']} frames, {s['keyframes']} keyframes, "
          f"{s['fps']:.1f} frames/s end to end, tracking median {s.get('track_ms_median', 0):.2f} ms/frame")
    if ev:
        print(f"ATE RMSE {ev['ate_rmse'] * 1000:.2f} mm (SE3-aligned, {ev['n_gt_matched']} poses), "
              f"RPE {ev['rpe_trans_rmse_per_s'] * 1000:.2f} mm/s, {ev['rpe_rot_rmse_per_s']:.3f} deg/s")
    print(f"outputs in {args.out / 'run'} (trajectory.txt, stats.json, eval.json, trajectory.png)")
    return 0


def cmd_synth(args) -> int:
    from .progress import Progress
    from .synth import render_sequence

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size expects WxH, e.g. 640x480, got {args.size!r}") from None
    bar = Progress(args.frames, "rendering")
    path = render_sequence(args.outdir, frames=args.frames, motion=args.motion, seed=args.seed,
                           width=w, height=h, noise_sigma=args.noise,
                           progress=lambda i, n: bar.update(i), overwrite=args.overwrite)
    print(path)
    return 0


def cmd_bench(args) -> int:
    from .bench import bench_tracking
    from .opencl import default_runtime

    rt = default_runtime(args.device)
    result = bench_tracking(args, rt, tracking_params(args, rt.name))
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:24s} {v}")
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
    from .tracking.params import TRACKING_PARAMS

    print(TRACKING_PARAMS.markdown())
    return 0


def _one_line(message: str) -> str:
    """A message on one line: continuation lines (e.g. a device listing) joined with spaces."""
    return " ".join(part.strip() for part in message.splitlines() if part.strip())


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handlers = {"run": lambda a: (cmd_run(a), 0)[1], "demo": cmd_demo, "synth": cmd_synth,
                "bench": cmd_bench, "devices": cmd_devices, "params": cmd_params}
    try:
        return handlers[args.command](args)
    except LsdflowError as exc:
        print(f"lsdflow: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lsdflow: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
