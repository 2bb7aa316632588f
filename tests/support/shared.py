"""Folders made once per test run and shared by all of its worker processes (``make test`` runs pytest-xdist).

The first worker that asks for a folder makes it while holding an exclusive lock; the others wait, then reuse it.
The folders live in the run's base temporary folder, which pytest deletes after a green run.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

_config: pytest.Config | None = None


def bind(config: pytest.Config) -> None:
    """Called by conftest.py at start-up: the run's temporary folder is found through this config."""
    global _config
    _config = config


def run_folder() -> Path:
    """The base temporary folder of the whole run: under xdist each worker's base folder is a child of the
    controller's (xdist's workermanage.py names it popen-gwN), without xdist it is the session's own."""
    if _config is None:
        raise RuntimeError("tests/conftest.py did not bind the pytest config (support.shared.bind)")
    base = _config._tmp_path_factory.getbasetemp()  # the factory behind the tmp_path_factory fixture
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def made_once(name: str, make: Callable[[Path], object]) -> Path:
    """The run's folder ``name``, filled by ``make(folder)`` in the first process that asks for it."""
    root = run_folder()
    folder, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)  # what a worker that died while making it left
            folder.mkdir(parents=True)
            make(folder)
            done.touch()
    return folder
