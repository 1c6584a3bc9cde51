"""Where the test run's CPU goes: the README's parallel test command, with every test's CPU time
(its own and its reaped children's, from ``getrusage``) and every Python process's CPU time at
its exit, printed as tables: per test file, per kind of process, the slowest tests.

    python benchmarks/bench_tests.py                  # the README's -n 3 run (about 5 min)
    python benchmarks/bench_tests.py -n 4             # another number of workers
    python benchmarks/bench_tests.py -- tests/test_hil.py -k lockstep

A test's "children" are the processes it started and reaped (a stack's plant and autopilot, a
CLI run); a process killed by a signal writes no exit record, so the per-kind table covers the
processes that exited normally (the plant and autopilot processes do, on SIGTERM too). The
records go to a temporary folder through a pytest plugin (``-p``) and a ``sitecustomize``
module put first on PYTHONPATH (which then runs the environment's own sitecustomize, if any).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]

PLUGIN = '''
import json, os, resource, time
import pytest
_out = None
def _cpu():
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime
@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    global _out
    if _out is None:
        name = os.environ.get("PYTEST_XDIST_WORKER", "main")
        _out = open(os.path.join(os.environ["BENCH_TESTS_DIR"], f"tests.{name}.jsonl"), "a")
    w0, (s0, c0) = time.time(), _cpu()
    yield
    s1, c1 = _cpu()
    _out.write(json.dumps({"id": item.nodeid, "wall": time.time() - w0, "self": s1 - s0,
                           "children": c1 - c0}) + "\\n")
    _out.flush()
'''

SITE = '''
import atexit, importlib.util, json, os, resource, sys, time
_dir = os.environ.get("BENCH_TESTS_DIR")
if _dir:
    _t0 = time.time()
    def _record():
        r = resource.getrusage(resource.RUSAGE_SELF)
        try:
            with open(os.path.join(_dir, f"proc.{os.getpid()}.json"), "w") as f:
                json.dump({"argv": list(getattr(sys, "orig_argv", sys.argv))[1:4],
                           "cpu": r.ru_utime + r.ru_stime, "wall": time.time() - _t0}, f)
        except OSError:
            pass
    atexit.register(_record)
# the environment's own sitecustomize, if there is one further down the path
_here = os.path.dirname(os.path.abspath(__file__))
for _p in sys.path:
    if _p and os.path.abspath(_p) != _here:
        _f = os.path.join(_p, "sitecustomize.py")
        if os.path.isfile(_f):
            _spec = importlib.util.spec_from_file_location("_site_customize_next", _f)
            _spec.loader.exec_module(importlib.util.module_from_spec(_spec))
            break
'''


def kind(argv: list[str]) -> str:
    """A process's kind from its command line (interpreter arguments after the executable)."""
    a = list(argv)
    while a and a[0].startswith("-") and a[0] not in ("-m", "-c"):
        a.pop(0)                                          # interpreter flags (-u, -B, ...)
    if a[:1] == ["-m"] and len(a) > 1:
        return f"-m {a[1]}"
    if a[:1] == ["-c"]:
        body = a[1] if len(a) > 1 else ""
        if "execnet" in body or "sys.stdin.readline" in body:
            return "xdist worker"
        if "multiprocessing" in body:
            return "multiprocessing child (Dask)"
        return "python -c"
    return Path(a[0]).name if a else "?"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", "--workers", type=int, default=3, help="xdist workers (default 3)")
    ap.add_argument("--top", type=int, default=15, help="rows of the per-file and per-test tables")
    ap.add_argument("pytest_args", nargs="*", help='after "--": what pytest runs instead of '
                    'the README\'s -m "not realtime" selection')
    args = ap.parse_args(argv)
    if args.workers < 0:
        ap.error("--workers must be >= 0")
    con = Console()
    with tempfile.TemporaryDirectory(prefix="bench_tests_") as tmp:
        logs = Path(tmp) / "logs"
        logs.mkdir()
        (Path(tmp) / "bench_tests_plugin.py").write_text(PLUGIN)
        (Path(tmp) / "sitecustomize.py").write_text(SITE)
        env = {**os.environ, "BENCH_TESTS_DIR": str(logs),
               "PYTHONPATH": os.pathsep.join([tmp, str(ROOT), os.environ.get("PYTHONPATH", "")])}
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "bench_tests_plugin"]
        if args.workers:
            cmd += ["-n", str(args.workers), "--dist", "loadgroup"]
        cmd += args.pytest_args or ["-m", "not realtime"]
        con.print(f"running: {' '.join(cmd[1:])}")
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, cwd=str(ROOT), env=env).returncode
        wall = time.perf_counter() - t0
        tests = [json.loads(ln) for f in logs.glob("tests.*.jsonl") for ln in f.read_text().splitlines()]
        procs = [json.loads(f.read_text()) for f in logs.glob("proc.*.json")]
    report(con, tests, procs, wall, args.top)
    return rc


def report(con: Console, tests: list[dict], procs: list[dict], wall: float, top: int) -> None:
    own = sum(t["self"] for t in tests)
    kids = sum(t["children"] for t in tests)
    con.print(f"{len(tests)} tests in {wall:.1f} s of wall time: {own + kids:.1f} s of CPU in "
              f"the tests ({own:.1f} in the test processes, {kids:.1f} in processes they started "
              f"and reaped), {sum(p['cpu'] for p in procs):.1f} s in the {len(procs)} Python "
              f"processes that exited normally")
    by_file: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0, 0])
    for t in tests:
        row = by_file[t["id"].split("::")[0]]
        row[0] += t["self"]
        row[1] += t["children"]
        row[2] += t["wall"]
        row[3] += 1
    tab = Table(title=f"per file, the {top} with the most CPU")
    for c in ("file", "tests", "CPU s (own)", "CPU s (children)", "wall s"):
        tab.add_column(c, justify="left" if c == "file" else "right")
    for f, (s, c, w, n) in sorted(by_file.items(), key=lambda kv: -(kv[1][0] + kv[1][1]))[:top]:
        tab.add_row(f, str(n), f"{s:.1f}", f"{c:.1f}", f"{w:.1f}")
    con.print(tab)
    by_kind: dict[str, list[float]] = defaultdict(lambda: [0, 0.0])
    for p in procs:
        row = by_kind[kind(p["argv"])]
        row[0] += 1
        row[1] += p["cpu"]
    tab = Table(title="Python processes by kind (those that exited normally)")
    for c in ("kind", "processes", "CPU s", "CPU s each"):
        tab.add_column(c, justify="left" if c == "kind" else "right")
    for k, (n, c) in sorted(by_kind.items(), key=lambda kv: -kv[1][1]):
        tab.add_row(k, str(n), f"{c:.1f}", f"{c / n:.2f}")
    con.print(tab)
    tab = Table(title=f"the {top} tests with the most CPU")
    for c in ("test", "CPU s (own + children)", "wall s"):
        tab.add_column(c, justify="left" if c == "test" else "right")
    for t in sorted(tests, key=lambda t: -(t["self"] + t["children"]))[:top]:
        tab.add_row(t["id"][:100], f"{t['self'] + t['children']:.1f}", f"{t['wall']:.1f}")
    con.print(tab)


if __name__ == "__main__":
    sys.exit(main())
