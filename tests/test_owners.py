"""Each file that crosses a stage is named in one module only, its owner (docs/architecture.md, "Files that cross a
stage"): every other module reaches it through the owner's constants and functions, so a renamed file or a new
column changes in one place. The test reads the source of the package and the CLI and fails on a string literal that
is such a file's name (or ends in ``/<name>``) outside its owner."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OWNERS = {
    "results.json": "nightbench/metrics/results.py",
    "per_image.csv": "nightbench/metrics/results.py",
    "dataset.json": "nightbench/datasets/layouts.py",
    "frames.csv": "nightbench/datasets/layouts.py",
    "gt_stats.csv": "nightbench/datasets/layouts.py",
    "skipped_frames.csv": "nightbench/datasets/layouts.py",
    "nightbench_provenance.json": "nightbench/datasets/layouts.py",
    "test_split.txt": "nightbench/datasets/layouts.py",
    ".predict.json": "nightbench/predictors/files.py",
    "predictions.npy": "nightbench/predictors/files.py",
    "leaderboard.csv": "nightbench/leaderboard/board.py",
    "run.json": "nightbench/train/loop.py",
    "best.pt": "nightbench/models/checkpoint.py",
    "last.pt": "nightbench/models/checkpoint.py",
    "report.html": "nightbench/report/html.py",
}


def literals(path: Path) -> list[tuple[int, str]]:
    """(line, value) of every str constant in a module."""
    tree = ast.parse(path.read_text(), str(path))
    return [(n.lineno, n.value) for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]


SOURCES = sorted(p for d in ("nightbench", "cli") for p in (ROOT / d).rglob("*.py"))


@pytest.mark.parametrize("name", sorted(OWNERS))
def test_a_cross_stage_file_is_named_by_its_owner_only(name):
    found = [f"{p.relative_to(ROOT)}:{line}" for p in SOURCES for line, v in literals(p)
             if (v == name or v.endswith("/" + name)) and p.relative_to(ROOT).as_posix() != OWNERS[name]]
    assert not found, f"{name} is named outside {OWNERS[name]}: {', '.join(found)}"
    owner = ROOT / OWNERS[name]
    assert any(v == name or v.endswith(name) for _, v in literals(owner)), f"{OWNERS[name]} does not name {name}"
