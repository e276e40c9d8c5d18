"""Batch evaluation: ``lsdflow eval SEQ... --out DIR [--ray ADDRESS]``.

One ``lsdflow run`` per sequence into ``DIR/<name>/`` (its usual outputs), then ``summary.csv``
and ``summary.json`` in DIR with a row per sequence: ATE, depth error, frames tracked, fps. With
``--ray`` every sequence is one Ray task (lsdflow.raytools; local Ray in the tests), else they
run in turn in this process. A sequence that fails is a row with ``ok`` false and its error: it
is reported, not lost, and the others still run. The command's exit status is 1 when any failed.

Names: the sequence folder's (or video file's stem); repeated names get ``-2``, ``-3``, ...
"""
from __future__ import annotations

import argparse
import csv
import io as _io
import math
import time
from pathlib import Path

from .errors import InputError

SUMMARY_FIELDS = ["name", "sequence", "ok", "error", "frames", "frames_tracked", "lost_frames",
                  "keyframes", "fps", "ate_rmse_m", "ate_align", "rpe_trans_rmse_m_per_s",
                  "depth_rel_err_median", "depth_rel_err_p90", "depth_coverage_mean",
                  "track_ms_median", "map_ms_median", "wall_s"]


def names_for(sequences: list[str]) -> list[str]:
    out, seen = [], {}
    for s in sequences:
        p = Path(s)
        base = (p.stem if p.is_file() else p.name) or "sequence"
        n = seen.get(base, 0) + 1
        seen[base] = n
        out.append(base if n == 1 else f"{base}-{n}")
    return out


def summary_row(name: str, sequence: str, result: dict) -> dict:
    """One summary row from cmd_run's result ({"summary", "eval"})."""
    s = result.get("summary", {})
    ev = result.get("eval") or {}
    tr = ev.get("trajectory", ev if "ate_rmse" in ev else {})
    depth = (ev.get("depth") or {}).get("overall", {})
    frames = s.get("frames")
    return {
        "name": name, "sequence": sequence, "ok": True, "error": None,
        "frames": frames, "frames_tracked": (frames - s.get("lost_frames", 0)) if frames else None,
        "lost_frames": s.get("lost_frames"), "keyframes": s.get("keyframes"), "fps": s.get("fps"),
        "ate_rmse_m": tr.get("ate_rmse"), "ate_align": tr.get("align"),
        "rpe_trans_rmse_m_per_s": tr.get("rpe_trans_rmse_per_s"),
        "depth_rel_err_median": depth.get("rel_err_median"),
        "depth_rel_err_p90": depth.get("rel_err_p90"),
        "depth_coverage_mean": depth.get("coverage_mean"),
        "track_ms_median": s.get("track_ms_median"),
        "map_ms_median": (s.get("map_ms") or {}).get("median"),
        "wall_s": s.get("wall_s"),
    }


def run_one(cmd_run, options: dict, sequence: str, out_dir: str, name: str) -> dict:
    """One sequence through ``cmd_run`` (lsdflow.cli's, passed in: this module does not import
    the command line) with ``options``; a summary row, never raises."""
    t0 = time.perf_counter()
    ns = argparse.Namespace(**dict(options, sequence=Path(sequence), out=str(out_dir)))
    try:
        result = cmd_run(ns, quiet=True)
        row = summary_row(name, sequence, result)
    except Exception as exc:  # noqa: BLE001 (reported in the summary, not lost)
        row = {f: None for f in SUMMARY_FIELDS}
        msg = str(exc).splitlines()[0] if str(exc) else ""
        row.update(name=name, sequence=sequence, ok=False, error=f"{type(exc).__name__}: {msg}",
                   wall_s=time.perf_counter() - t0)
    return row


def run_options(args) -> dict:
    """The options of ``lsdflow run`` from the eval command's arguments: all of them but the
    sequences, the output folder and --ray (the parsers share the sequence and device options)."""
    skip = {"sequences", "out", "ray", "command", "quiet"}
    return {k: v for k, v in vars(args).items() if k not in skip} | {"quiet": True}


def evaluate(cmd_run, sequences: list[str], out: Path, options: dict,
             ray_address: str | None = None, progress: bool = True) -> list[dict]:
    """Run every sequence (in Ray tasks with ``ray_address``) and write the summaries."""
    from .progress import Progress

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    for s in sequences:
        if not Path(s).exists():
            raise InputError(f"{s}: no such sequence")
    names = names_for([str(s) for s in sequences])
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(s), str(out / n), n) for s, n in zip(sequences, names)]
    bar = Progress(len(jobs), "eval", enabled=progress)
    rows: list[dict] = []
    if ray_address:
        from .raytools import ray_init

        ray = ray_init(ray_address)
        task = ray.remote(num_cpus=1, max_retries=0)(run_one)
        refs = [task.remote(cmd_run, options, s, d, n) for s, d, n in jobs]
        for (s, _, n), ref in zip(jobs, refs):
            try:
                row = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 (the task itself died: still a row)
                row = {f: None for f in SUMMARY_FIELDS}
                row.update(name=n, sequence=s, ok=False,
                           error=f"task failed: {type(exc).__name__}: {str(exc).splitlines()[0]}")
            rows.append(row)
            bar.update(len(rows), n)
    else:
        for s, d, n in jobs:
            rows.append(run_one(cmd_run, options, s, d, n))
            bar.update(len(rows), n)
    bar.close()
    write_summary(out, rows)
    return rows


def write_summary(out: Path, rows: list[dict]) -> None:
    from .io import write_json, write_text

    buf = _io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=SUMMARY_FIELDS)
    wr.writeheader()
    for r in rows:
        wr.writerow({k: r.get(k) for k in SUMMARY_FIELDS})
    write_text(out / "summary.csv", buf.getvalue())
    write_json(out / "summary.json", {"sequences": rows,
                                      "failed": [r["name"] for r in rows if not r["ok"]]})


def add_parser(sub, add_sequence_args, add_device_args) -> None:
    p = sub.add_parser("eval", help="run and evaluate many sequences; a summary row per sequence")
    p.add_argument("sequences", nargs="+", metavar="SEQ", help="sequence folders or videos")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output folder: DIR/<name>/ per sequence, summary.csv, summary.json")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="one Ray task per sequence: a cluster address, auto, or local")
    p.add_argument("--pose-source", choices=("track", "groundtruth"), default="track")
    p.add_argument("--depth-source", choices=("mapping", "dataset"), default="mapping")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--affine", choices=("off", "gain", "gain-offset"), default="gain",
                   help="brightness model, as lsdflow run --affine (docs/photometric.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sequence_args(p)
    add_device_args(p)


def cmd_eval(args, cmd_run) -> int:
    # options every sequence shares: refused once, before any folder is made or run started
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError(f"--max-frames must be at least 1, got {args.max_frames}")
    if args.fps is not None and not (args.fps > 0 and math.isfinite(args.fps)):
        raise InputError(f"--fps must be a positive number of frames per second, got {args.fps}")
    if args.ray:
        from .raytools import ray_init

        ray_init(args.ray)
    rows = evaluate(cmd_run, [str(s) for s in args.sequences], args.out, run_options(args), args.ray,
                    progress=not args.quiet)
    for r in rows:
        if r["ok"]:
            ate = "-" if r["ate_rmse_m"] is None else f"{1000 * r['ate_rmse_m']:.1f} mm"
            dep = "-" if r["depth_rel_err_median"] is None else \
                f"{100 * r['depth_rel_err_median']:.1f} %"
            print(f"{r['name']:24s} ATE {ate:>10s}  depth {dep:>7s}  tracked "
                  f"{r['frames_tracked']}/{r['frames']}  {r['fps']:.1f} fps")
        else:
            print(f"{r['name']:24s} FAILED: {r['error']}")
    print(f"summary: {args.out / 'summary.csv'}")
    return 1 if any(not r["ok"] for r in rows) else 0
