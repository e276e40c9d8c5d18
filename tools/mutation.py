#!/usr/bin/env python3
"""The mutation check: does each stage's test file catch a small change to that stage?

Reads tools/mutations.toml (a list of small source changes, each with the stage test files that
must catch it), copies the repository's host/, kernels/, tuning/, tests/, datasets/ and
pyproject.toml to a temporary folder, makes that copy importable as ``lsdflow`` (a folder
holding only a symlink ``lsdflow -> copy/host``, first on PYTHONPATH; ``copy/host/kernels`` and
``copy/host/tuning`` link to the copy's kernels/ and tuning/, so lsdflow.resources finds the
copy's kernels and never the editable install's), checks that the unmutated copy passes every
named test file, then per mutation: applies it, runs its test files (pytest -x), restores it.

A mutation is CAUGHT when a named test fails, MISSED when they all pass, BROKEN when the mutated
source does not build (an OpenCL build error or a Python syntax error: the mutation is wrong,
not the tests), TIMEOUT when the tests give no result in time. Exit 0 when every mutation is
caught, 1 when any is missed, broken or timed out (0 with --allow-missed), 2 when the check cannot run (a snippet not found exactly once, a stage with
no mutation, the unmutated copy failing its tests). See docs/testing.md.

    .venv/bin/python tools/mutation.py                 # all mutations
    .venv/bin/python tools/mutation.py --list          # the list, nothing run
    .venv/bin/python tools/mutation.py --check         # the list fits the sources? (seconds)
    .venv/bin/python tools/mutation.py --only map-epipolar-grad,track-residual-weight
    .venv/bin/python tools/mutation.py --stage tracking/ --allow-missed --json out.json
"""
from __future__ import annotations

import argparse
import fcntl
import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
LIST = Path(__file__).resolve().parent / "mutations.toml"
#: the copy lives at a fixed path, made afresh each run: PoCL's build cache is keyed by the
#: kernels' include path, so the unmutated programs stay cached from one run to the next
WORKDIR = Path.home() / ".cache" / "lsdflow-mutation"
COPIED = ("host", "kernels", "tuning", "tests", "datasets", "pyproject.toml")

#: every kernel stage of every pipeline: the list must cover each one
STAGES = (
    "tracking/read", "tracking/project", "tracking/interp", "tracking/residual",
    "tracking/accumulate", "tracking/fused",
    "mapping/unpack", "mapping/check", "mapping/epipolar", "mapping/generate", "mapping/fetch",
    "mapping/subpixel", "mapping/lpu", "mapping/depth", "mapping/integrate", "mapping/fill",
    "mapping/regularize", "mapping/pack", "mapping/lifecycle", "mapping/fused",
    "pyramid/image", "pyramid/keyframe",
    # the Sim(3) pipeline (its project and interp stages are the tracking bodies)
    "sim3/read", "sim3/depth", "sim3/residual", "sim3/accumulate", "sim3/fused",
)
#: what a pytest failure of a mutated source that does not build looks like
BUILD_ERROR = re.compile(r"clBuildProgram|BUILD_PROGRAM_FAILURE|build program failure|"
                         r"SyntaxError|IndentationError", re.IGNORECASE)


class SetupError(Exception):
    """The check cannot run (exit 2)."""


@dataclass
class Edit:
    files: list[str]         #: where the snippet may be (it must occur once in all of them)
    find: str
    replace: str

    def locate(self, root: Path) -> tuple[list[str], list[str]]:
        """(files holding the snippet, one entry per occurrence; files that do not exist)."""
        hits, missing = [], []
        for name in self.files:
            f = root / name
            if not f.is_file():
                missing.append(name)
                continue
            hits += [name] * f.read_text().count(self.find)
        return hits, missing


@dataclass
class Mutation:
    id: str
    stage: str
    edits: list[Edit]
    tests: list[str]
    why: str
    also: list[str] = field(default_factory=list)


@dataclass
class Outcome:
    mutation: Mutation
    verdict: str             #: CAUGHT, MISSED, BROKEN, TIMEOUT
    seconds: float
    failed: list[str]        #: the failing test ids (CAUGHT) or the build error line (BROKEN)
    also: str = ""           #: with --also: caught / missed by the extra files


# ----------------------------------------------------------------------------- the list ----
def load(path: Path) -> list[Mutation]:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SetupError(f"{path}: {exc}") from None
    out, seen = [], set()
    for k, m in enumerate(data.get("mutation", [])):
        where = f"{path.name}: mutation {k + 1} ({m.get('id', '?')})"
        for key in ("id", "stage", "tests", "why"):
            if not m.get(key):
                raise SetupError(f"{where}: field {key!r} is missing or empty")
        if m["id"] in seen:
            raise SetupError(f"{where}: id {m['id']!r} used twice")
        seen.add(m["id"])
        def files(f):
            return [f] if isinstance(f, str) else list(f)
        if "edits" in m:
            edits = [Edit(files(e["file"]), e["find"], e["replace"]) for e in m["edits"]]
        elif all(key in m for key in ("file", "find", "replace")):
            edits = [Edit(files(m["file"]), m["find"], m["replace"])]
        else:
            raise SetupError(f"{where}: needs file, find and replace (or edits = [...])")
        out.append(Mutation(m["id"], m["stage"], edits, list(m["tests"]), m["why"],
                            list(m.get("also", []))))
    if not out:
        raise SetupError(f"{path}: no [[mutation]] entries")
    return out


def check_list(mutations: list[Mutation], root: Path, require_all_stages: bool) -> None:
    """Every snippet occurs exactly once, every test file exists, every stage is covered."""
    problems = []
    for m in mutations:
        for e in m.edits:
            hits, missing = e.locate(root)
            if len(missing) == len(e.files):
                problems.append(f"{m.id}: {' / '.join(e.files)} does not exist")
                continue
            if len(hits) != 1:
                problems.append(f"{m.id}: the snippet occurs {len(hits)} times in "
                                f"{' + '.join(e.files)} (must be 1): {e.find.strip()[:70]!r}")
            if e.find == e.replace:
                problems.append(f"{m.id}: find and replace are the same")
        for t in m.tests + m.also:
            if not (root / t).is_file():
                problems.append(f"{m.id}: test file {t} does not exist")
    if require_all_stages:
        covered = {m.stage for m in mutations}
        problems += [f"stage {s} has no mutation" for s in STAGES if s not in covered]
    if problems:
        raise SetupError("the mutation list does not fit the sources:\n  " + "\n  ".join(problems))


# ------------------------------------------------------------------------------ the copy ----
def make_copy(tmp: Path, from_head: bool) -> tuple[Path, Path]:
    """(copy, shim): the repository copy and the folder to put first on PYTHONPATH."""
    for old in ("repo", "shim"):
        shutil.rmtree(tmp / old, ignore_errors=True)
    copy = tmp / "repo"
    copy.mkdir()
    names = [n for n in COPIED if (REPO / n).exists()]
    if from_head:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", "HEAD", *names],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(copy)], input=archive, check=True)
    else:
        ignore = shutil.ignore_patterns("__pycache__", ".pytest_cache", "*.pyc")
        for n in names:
            src = REPO / n
            if src.is_dir():
                shutil.copytree(src, copy / n, ignore=ignore, symlinks=True)
            else:
                shutil.copy2(src, copy / n)
    for data in ("kernels", "tuning"):  # lsdflow.kernels / lsdflow.tuning inside the copy
        link = copy / "host" / data
        if link.exists() or link.is_symlink():
            raise SetupError(f"{link} already exists: the copy cannot be made importable")
        link.symlink_to(Path("..") / data)
    shim = tmp / "shim"
    shim.mkdir()
    (shim / "lsdflow").symlink_to(copy / "host")
    return copy, shim


def environment(shim: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(shim)] + [p for p in
                                         env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("POCL_CACHE_DIR", str(Path.home() / ".cache" / "lsdflow-pocl"))
    # the copy has no ../shared beside it: point the real-data tests at this checkout's
    shared = REPO.parent / "shared"
    if "LSDFLOW_SHARED" not in env and shared.is_dir():
        env["LSDFLOW_SHARED"] = str(shared)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def check_copy_is_imported(python: str, copy: Path, env: dict[str, str]) -> None:
    probe = ("import lsdflow, lsdflow.resources as r; "
             "print(lsdflow.__file__); print(r.kernel_dir()); print(r.tuning_dir())")
    res = subprocess.run([python, "-c", probe], cwd=copy, env=env, capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise SetupError(f"the copy does not import as lsdflow:\n{res.stderr}")
    paths = [Path(p).resolve() for p in res.stdout.split()]
    outside = [p for p in paths if copy.resolve() not in p.parents]
    if outside:
        raise SetupError(f"lsdflow resolves outside the copy ({copy}): {outside}")


# ------------------------------------------------------------------------------- running ----
def pytest(python: str, copy: Path, env: dict[str, str], files: list[str], timeout: float,
           stop_first: bool) -> tuple[int | None, str]:
    cmd = [python, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfEs", "--no-header",
           *(["-x"] if stop_first else []), *files]
    try:
        res = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True,
                             timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout or ""
        return None, out.decode() if isinstance(out, bytes) else out
    return res.returncode, res.stdout + res.stderr


def failed_tests(output: str) -> list[str]:
    return re.findall(r"^(?:FAILED|ERROR) (\S+)", output, re.MULTILINE)


def summary_line(output: str) -> str:
    """pytest's last line ("3 passed, 1 skipped in 2.0s"), or the output's last line."""
    lines = output.strip().splitlines() or ["(no output)"]
    counts = [ln for ln in lines if re.search(r"\d+ (passed|failed|errors?|skipped)", ln)]
    return (counts or lines)[-1].strip("= ")


def apply(copy: Path, m: Mutation) -> dict[Path, str]:
    """Apply m's edits to the copy; returns {file: original text} to restore."""
    originals: dict[Path, str] = {}
    for e in m.edits:
        hits, _ = e.locate(copy)
        if len(hits) != 1:
            for g, text in originals.items():
                g.write_text(text)
            raise SetupError(f"{m.id}: snippet not found exactly once in the copy's "
                             f"{' + '.join(e.files)}")
        f = copy / hits[0]
        current = f.read_text()
        originals.setdefault(f, current)
        f.write_text(current.replace(e.find, e.replace, 1))
    return originals


def run_mutation(python: str, copy: Path, env: dict[str, str], m: Mutation, timeout: float,
                 with_also: bool) -> Outcome:
    t0 = time.monotonic()
    originals = apply(copy, m)
    try:
        rc, out = pytest(python, copy, env, m.tests, timeout, stop_first=True)
        also = ""
        if with_also and m.also:
            arc, _ = pytest(python, copy, env, m.also, timeout, stop_first=True)
            also = "caught" if arc not in (0, 5) else "missed"
    finally:
        for f, text in originals.items():
            f.write_text(text)
    seconds = time.monotonic() - t0
    if rc is None:
        return Outcome(m, "TIMEOUT", seconds, [f"no result within {timeout:.0f} s"], also)
    if rc == 0:
        return Outcome(m, "MISSED", seconds, [], also)
    if rc == 5:
        return Outcome(m, "BROKEN", seconds, ["pytest collected no tests"], also)
    build = [ln.strip() for ln in out.splitlines() if BUILD_ERROR.search(ln)]
    if build:
        return Outcome(m, "BROKEN", seconds, build[:1], also)
    return Outcome(m, "CAUGHT", seconds, failed_tests(out) or [summary_line(out)], also)


# ---------------------------------------------------------------------------------- main ----
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--list", action="store_true", help="print the mutations and exit")
    p.add_argument("--check", action="store_true",
                   help="only check the list against the sources (snippets, files, stages)")
    p.add_argument("--only", help="comma-separated mutation ids")
    p.add_argument("--stage", help="only mutations whose stage starts with this (e.g. mapping/)")
    p.add_argument("--allow-missed", action="store_true",
                   help="report missed mutations but exit 0")
    p.add_argument("--from-head", action="store_true",
                   help="copy the committed tree (git HEAD) instead of the working tree")
    p.add_argument("--also", action="store_true",
                   help="also run each mutation's 'also' files (e.g. end-to-end tests), for information")
    p.add_argument("--no-baseline", action="store_true",
                   help="skip running the unmutated copy's tests first (not recommended)")
    p.add_argument("--timeout", type=float, default=900.0,
                   help="seconds per pytest run (default 900)")
    p.add_argument("--python", default=sys.executable, help="the interpreter with pytest")
    p.add_argument("--workdir", type=Path, default=WORKDIR,
                   help=f"where the copy is made, afresh each run (default {WORKDIR})")
    p.add_argument("--keep", action="store_true", help="keep the copy after the run")
    p.add_argument("--json", type=Path, help="write the results to this file")
    p.add_argument("--list-file", type=Path, default=LIST, help="the mutation list (TOML)")
    return p.parse_args(argv)


def select(mutations: list[Mutation], args: argparse.Namespace) -> list[Mutation]:
    chosen = mutations
    if args.only:
        ids = [s.strip() for s in args.only.split(",") if s.strip()]
        unknown = sorted(set(ids) - {m.id for m in mutations})
        if unknown:
            raise SetupError(f"--only: unknown mutation ids {unknown}")
        chosen = [m for m in chosen if m.id in ids]
    if args.stage:
        chosen = [m for m in chosen if m.stage.startswith(args.stage)]
    if not chosen:
        raise SetupError("no mutation selected")
    return chosen


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t_start = time.monotonic()
    try:
        mutations = load(args.list_file)
        if args.list:
            for m in mutations:
                print(f"{m.id:32s} {m.stage:30s} {', '.join(m.tests)}\n{'':32s} {m.why}")
            return 0
        chosen = select(mutations, args)
        tmp = args.workdir
        tmp.mkdir(parents=True, exist_ok=True)
        lock = open(tmp / ".lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SetupError(f"another mutation check is running in {tmp} (use --workdir)") \
                from None
        try:
            copy, shim = make_copy(tmp, args.from_head)
            # the full list always fits the sources and covers every stage, whatever is run
            check_list(mutations, copy, require_all_stages=True)
            if args.check:
                print(f"mutation list: {len(mutations)} mutations fit the "
                      f"{'committed' if args.from_head else 'working'} tree, every stage covered")
                return 0
            env = environment(shim)
            check_copy_is_imported(args.python, copy, env)
            print(f"mutation check: {len(chosen)} of {len(mutations)} mutations, copy in {copy}",
                  flush=True)
            files = sorted({t for m in chosen for t in m.tests + (m.also if args.also else [])})
            if not args.no_baseline:
                t0 = time.monotonic()
                rc, out = pytest(args.python, copy, env, files, args.timeout * 4, stop_first=False)
                line = summary_line(out)
                print(f"baseline (unmutated copy, {len(files)} files): {line}"
                      f" [{time.monotonic() - t0:.0f} s]", flush=True)
                if rc != 0:
                    raise SetupError("the unmutated copy fails its tests, so no mutation result "
                                     "would mean anything:\n  " +
                                     "\n  ".join(failed_tests(out)[:20] or out.splitlines()[-20:]))
                if " skipped" in line:
                    print("  note: tests skipped in the baseline:\n    " +
                          "\n    ".join(re.findall(r"^SKIPPED .*$", out, re.MULTILINE)[:10]))
            outcomes = []
            for k, m in enumerate(chosen, 1):
                o = run_mutation(args.python, copy, env, m, args.timeout, args.also)
                outcomes.append(o)
                detail = o.failed[0] if o.failed else ", ".join(m.tests)
                extra = f" (also: {o.also})" if o.also else ""
                print(f"[{k:2d}/{len(chosen)}] {o.verdict:7s} {m.id:32s} {o.seconds:6.1f} s  "
                      f"{detail}{extra}", flush=True)
        finally:
            if args.keep:
                print(f"kept {tmp / 'repo'}")
            else:
                for old in ("repo", "shim"):
                    shutil.rmtree(tmp / old, ignore_errors=True)
            lock.close()
    except SetupError as exc:
        print(f"mutation check: error: {exc}", file=sys.stderr)
        return 2
    total = time.monotonic() - t_start
    counts = {v: sum(o.verdict == v for o in outcomes) for v in ("CAUGHT", "MISSED", "BROKEN",
                                                                 "TIMEOUT")}
    print(f"\n{counts['CAUGHT']} caught, {counts['MISSED']} missed, {counts['BROKEN']} broken, "
          f"{counts['TIMEOUT']} timed out, of {len(outcomes)}; total wall time {total:.0f} s")
    for o in outcomes:
        if o.verdict != "CAUGHT":
            print(f"  {o.verdict} {o.mutation.id} ({o.mutation.stage}): {o.mutation.why}"
                  f"\n      by {', '.join(o.mutation.tests)}"
                  + (f": {o.failed[0]}" if o.failed else ""))
    if args.json:
        args.json.write_text(json.dumps({
            "total_seconds": round(total, 1),
            "results": [{"id": o.mutation.id, "stage": o.mutation.stage, "verdict": o.verdict,
                         "seconds": round(o.seconds, 1), "tests": o.mutation.tests,
                         "failed": o.failed, "also": o.also} for o in outcomes]}, indent=1))
    bad = counts["MISSED"] + counts["BROKEN"] + counts["TIMEOUT"]
    return 0 if bad == 0 or args.allow_missed else 1


if __name__ == "__main__":
    sys.exit(main())
