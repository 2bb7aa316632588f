"""The one synthetic nuScenes dataroot of the test run: generated once per run and shared by every module and test
worker (support.shared): scene-0001 and scene-0002 day, scene-0003 and scene-0004 night (in each condition one to
train on, one to test), scene-0005 rain, 1 s each. Test modules use these helpers directly or through the
``synth_nuscenes_root`` fixture."""

from __future__ import annotations

import functools
from pathlib import Path

from support.shared import made_once

VERSION = "v1.0-mini"
SYNTH = {"day_scenes": 2, "night_scenes": 2, "rain_scenes": 1, "seconds_per_scene": 1.0, "seed": 0}


@functools.lru_cache(maxsize=1)
def synthetic_dataroot() -> Path:
    """Write the synthetic nuScenes once per test run and return its dataroot."""
    from nightbench.synth import write_nuscenes_logs

    folder = made_once("synth_nuscenes", lambda f: write_nuscenes_logs(f / "nuscenes", version=VERSION,
                                                                        progress=False, **SYNTH))
    return folder / "nuscenes"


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
