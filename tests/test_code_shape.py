"""Code shape (issue 25): no function of the package, the CLI, the split tools or the benchmarks is longer than
``MAX_LINES`` lines, from its ``def`` line to its last line. The synthetic world (``nightbench/synth/``) is exempt."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 60
FOLDERS = ("nightbench", "cli", "splits", "benchmarks")
EXEMPT = (ROOT / "nightbench" / "synth",)


def checked_files() -> list[Path]:
    """Every .py file under ``FOLDERS``, except those under ``EXEMPT`` and in ``__pycache__``."""
    files = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "__pycache__" in path.parts or any(path.is_relative_to(e) for e in EXEMPT):
                continue
            files.append(path)
    return files


def function_lengths(path: Path) -> Iterator[tuple[str, int]]:
    """(qualified name, lines from ``def`` to the last line) of every function and method in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))

    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, int]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                yield name, child.end_lineno - child.lineno + 1
                yield from walk(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def test_the_checked_folders_hold_python_files():
    names = {p.relative_to(ROOT).parts[0] for p in checked_files()}
    assert names == set(FOLDERS)


def test_no_function_is_longer_than_60_lines():
    long = [f"{path.relative_to(ROOT)}:{name}:{n}" for path in checked_files()
            for name, n in function_lengths(path) if n > MAX_LINES]
    assert not long, f"functions longer than {MAX_LINES} lines (split them):\n" + "\n".join(long)
