"""Benchmark: the wall time of the commands README names, whole processes as a user runs them, written to
docs/timings.md (``benchmarks/timings_table.py``): ``nightbench demo --quick`` (and with ``--full`` the full demo)
in a fresh folder, and the test suite as ``make test`` runs it (``--suite``; ruff, then pytest on two workers).
Bytecode caches are allowed (users have them). Run: ``python benchmarks/command_times.py [--full] [--suite]``."""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timings_table import record  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd: list[str], cwd: Path) -> tuple[float, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return time.perf_counter() - t0, p.stdout


def minutes(s: float) -> str:
    return f"{int(s // 60)} min {s % 60:.0f} s" if s >= 60 else f"{s:.0f} s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="also the full demo (several minutes)")
    ap.add_argument("--suite", action="store_true", help="also the test suite (about six minutes)")
    args = ap.parse_args()
    nightbench = [sys.executable, "-m", "nightbench.cli.main"]
    runs = [("`nightbench demo --quick` in a fresh folder", ["demo", "--quick", "--no-progress"])]
    if args.full:
        runs.append(("`make demo` (`nightbench demo`) in a fresh folder", ["demo", "--no-progress"]))
    for what, cmd in runs:
        tmp = Path(tempfile.mkdtemp(prefix="nightbench-demo-"))
        try:
            load = os.getloadavg()[0]
            seconds, _ = timed([*nightbench, *cmd, "--out", str(tmp / "out")], ROOT)
            record(what, minutes(seconds), load)
            print(f"{what}: {minutes(seconds)} (load {load:.2f} at the start)")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    if args.suite:
        load = os.getloadavg()[0]
        seconds, out = timed(["make", "test"], ROOT)
        summary = next((ln for ln in reversed(out.splitlines()) if re.search(r"\d+ passed", ln)), "")
        record("`make test` in the checkout (ruff, then pytest on 2 workers)",
               f"{minutes(seconds)}; {summary.strip('= ')}", load)
        print(f"make test: {minutes(seconds)}: {summary} (load {load:.2f} at the start)")


if __name__ == "__main__":
    main()
