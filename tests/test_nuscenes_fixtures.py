"""Shared synthetic nuScenes for the nuScenes builder tests: generated once per test session (cached helpers, so
several test modules share one copy), with two night scenes (one to train on, one to test), one day and one rain
scene. Test modules wrap these helpers in their own fixtures."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

import pytest

VERSION = "v1.0-mini"
SYNTH = {"day_scenes": 1, "night_scenes": 2, "rain_scenes": 1, "seconds_per_scene": 1.0, "seed": 0}


@functools.lru_cache(maxsize=1)
def synthetic_dataroot() -> Path:
    """Write the synthetic nuScenes once (removed at exit) and return its dataroot."""
    from nightbench.synth import write_nuscenes_logs

    tmp = Path(tempfile.mkdtemp(prefix="nightbench-ns-"))
    atexit.register(shutil.rmtree, tmp, True)
    return Path(write_nuscenes_logs(tmp / "nuscenes", version=VERSION, progress=False, **SYNTH))


@functools.lru_cache(maxsize=1)
def synthetic_nusc():
    """The devkit's NuScenes over :func:`synthetic_dataroot` (loaded once)."""
    from nightbench.readers.nuscenes import open_nuscenes

    return open_nuscenes(synthetic_dataroot(), VERSION)


@functools.lru_cache(maxsize=1)
def synthetic_truth():
    """The synthetic world's analytic truth for :func:`synthetic_dataroot`."""
    from nightbench.synth import load_truth

    return load_truth(synthetic_dataroot())


@pytest.mark.slow  # generates the shared synthetic dataroot (about 30 s of CPU) when it runs first
def test_synthetic_dataroot_has_the_tables_and_files():
    root = synthetic_dataroot()
    assert (root / VERSION / "sample_data.json").is_file()
    nusc = synthetic_nusc()
    for rec in nusc.sample_data[:50]:
        assert (root / rec["filename"]).is_file()
