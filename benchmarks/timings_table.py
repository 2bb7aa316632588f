"""The one table of measured run times, ``docs/timings.md``: benchmarks call :func:`record` with what they measured,
so the table is written by the measurements, never typed by hand. A row is keyed by its ``what``; a new measurement
of the same ``what`` replaces the row."""

from __future__ import annotations

import datetime
import os
import subprocess
from pathlib import Path

TABLE = Path(__file__).resolve().parents[1] / "docs" / "timings.md"
HEADER = ("| what | measured | commit | machine | load at start | result |\n"
          "| --- | --- | --- | --- | --- | --- |\n")
START, END = "<!-- rows: written by benchmarks/timings_table.py -->", "<!-- end of rows -->"


def machine() -> str:
    """The machine in a few words: CPUs and memory."""
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"{os.cpu_count()} CPUs, {mem:.0f} GiB"


def commit() -> str:
    p = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=TABLE.parents[1], capture_output=True, text=True)
    return p.stdout.strip() or "?"


def record(what: str, result: str, load: float) -> None:
    """Put the row for ``what`` (replacing an earlier one) into docs/timings.md, between the row markers."""
    text = TABLE.read_text()
    head, rest = text.split(START, 1)
    rows_text, tail = rest.split(END, 1)
    rows = [r for r in rows_text.strip().splitlines()[2:] if r.strip() and not r.startswith(f"| {what} |")]
    today = datetime.date.today().isoformat()
    rows.append(f"| {what} | {today} | {commit()} | {machine()} | {load:.2f} | {result} |")
    TABLE.write_text(f"{head}{START}\n{HEADER}" + "\n".join(rows) + f"\n{END}{tail}")
