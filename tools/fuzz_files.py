#!/usr/bin/env python3
"""Hostile files through the real CLI, one subprocess each, measured: wall time, CPU time and
peak memory (the child's own ``rusage`` from ``wait4``), tracebacks, exit status, and whether
each outcome holds (tests/hostile_files.py: one line naming the file, a refused output never
written, ...). The same cases tests/test_files_fuzz.py runs in-process, here rendered for real.

    tools/fuzz_files.py [--json] [--only plot] [--every 3] [--pythonpath OLD_SRC]
                        [--max-wall-s 2] [--max-rss-mb 300]

``--pythonpath`` runs another checkout's rtdpd (e.g. ``git archive`` of an older commit) on the
same cases, for a before/after. Exit status 1 when a case has a traceback, is wrong, or goes
over a bound (CPU time is the bound on a loaded machine; wall time is reported beside it).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hostile_files import Case, Outcome, problems  # beside the tests that share it; imports no rtdpd


def _generate(root: Path) -> list[Case]:
    """The cases, written by a child process: this one stays small (no numpy, no rtdpd), so the
    peak memory measured for each child is its own and not a copy of ours (a child's ``maxrss``
    starts at its parent's when it is spawned by vfork or fork)."""
    code = (
        "import dataclasses, json, sys; from pathlib import Path; from hostile_files import make_cases; "
        "json.dump([dataclasses.asdict(c) for c in make_cases(Path(sys.argv[1]))], sys.stdout)"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "tests"))
    out = subprocess.run([sys.executable, "-c", code, str(root)], env=env, check=True, capture_output=True).stdout
    return [Case(**{**c, "argv": tuple(c["argv"]), "exit": tuple(c["exit"])}) for c in json.loads(out)]


def run(case: Case, env: dict[str, str], timeout_s: float, limit_mb: float, cwd: Path) -> dict[str, Any]:
    """One case as ``python -m rtdpd ARGV``: its outcome and its own resource use. The child's
    data segment is capped at ``limit_mb`` (an old build once took 6 GB on /dev/zero)."""

    def cap() -> None:
        limit = int(limit_mb * 1024 * 1024)
        resource.setrlimit(resource.RLIMIT_DATA, (limit, limit))

    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtdpd", *case.argv],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=cwd,  # not the checkout: ``-m`` puts the working directory first on sys.path (--pythonpath)
        preexec_fn=cap,  # the parent has no other thread running here
    )
    killed = threading.Event()

    def kill() -> None:
        killed.set()
        proc.kill()

    timer = threading.Timer(timeout_s, kill)
    timer.start()
    chunks: dict[str, bytes] = {}

    def drain(name: str, pipe: Any) -> None:
        chunks[name] = pipe.read()

    # Both pipes read to their end (the child may write more than a pipe holds), then the child
    # reaped here, not by Popen, for its own rusage.
    readers = [threading.Thread(target=drain, args=(n, p)) for n, p in (("out", proc.stdout), ("err", proc.stderr))]
    try:
        for t in readers:
            t.start()
        for t in readers:
            t.join()
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    finally:
        timer.cancel()
    out, err = chunks.get("out", b""), chunks.get("err", b"")
    wall = time.monotonic() - t0
    code = None if killed.is_set() else proc.returncode
    text_err = err.decode("utf-8", "replace")
    crash = text_err if "Traceback (most recent call last)" in text_err else None
    outcome = Outcome(code, out.decode("utf-8", "replace"), text_err, crash)
    bad = problems(case, outcome) if code is not None else [f"killed after {timeout_s:g} s"]
    return {
        "case": case.name,
        "exit": code,
        "wall_s": round(wall, 3),
        "cpu_s": round(usage.ru_utime + usage.ru_stime, 3),
        "rss_mb": round(usage.ru_maxrss / 1024, 1),
        "traceback": crash is not None,
        "problems": bad,
        "stderr": text_err.strip().splitlines()[-1][:200] if text_err.strip() else "",
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="one JSON object: figures and every case")
    ap.add_argument("--only", default="", help="cases whose name contains this")
    ap.add_argument("--every", type=int, default=1, help="run every n-th case (a quick sample)")
    ap.add_argument("--pythonpath", help="run the rtdpd found here instead (a before/after)")
    ap.add_argument("--timeout-s", type=float, default=30.0)
    ap.add_argument("--limit-mb", type=float, default=2048.0, help="cap on each child's data segment")
    ap.add_argument("--max-cpu-s", type=float, default=2.0)
    ap.add_argument("--max-rss-mb", type=float, default=300.0)
    args = ap.parse_args()
    env = dict(os.environ, MPLBACKEND="Agg")
    if args.pythonpath:
        env["PYTHONPATH"] = args.pythonpath
    with tempfile.TemporaryDirectory(prefix="rtdpd-fuzz-files-") as tmp:
        cases = [c for c in _generate(Path(tmp) / "cases") if args.only in c.name][:: args.every]
        results = []
        for i, case in enumerate(cases):
            results.append(run(case, env, args.timeout_s, args.limit_mb, Path(tmp)))
            if not args.json:
                r = results[-1]
                flag = "FAIL" if r["problems"] else "ok"
                print(f"{i + 1:4d}/{len(cases)} {flag:4s} exit {r['exit']!s:4s} {r['wall_s']:6.2f} s "
                      f"{r['cpu_s']:6.2f} s cpu {r['rss_mb']:7.1f} MB  {case.name}"
                      + (f"  <- {r['problems'][0][:120]}" if r["problems"] else ""), flush=True)  # fmt: skip
    over = [r for r in results if r["cpu_s"] > args.max_cpu_s or r["rss_mb"] > args.max_rss_mb]
    figures = {
        "cases": len(results),
        "tracebacks": sum(r["traceback"] for r in results),
        "killed": sum(r["exit"] is None for r in results),
        "wrong": sum(bool(r["problems"]) for r in results),
        "exit_codes": {str(k): sum(r["exit"] == k for r in results) for k in sorted({r["exit"] for r in results}, key=str)},  # noqa: E501
        "wall_s_max": max((r["wall_s"] for r in results), default=0.0),
        "wall_s_median": statistics.median([r["wall_s"] for r in results]) if results else 0.0,
        "cpu_s_max": max((r["cpu_s"] for r in results), default=0.0),
        "rss_mb_max": max((r["rss_mb"] for r in results), default=0.0),
        "over_bounds": [r["case"] for r in over],
    }
    if args.json:
        print(json.dumps({**figures, "results": results}))
    else:
        print(json.dumps(figures, indent=2))
    return 1 if figures["tracebacks"] or figures["wrong"] or over else 0


if __name__ == "__main__":
    sys.exit(main())
