"""The synthetic nuScenes dataroots of the test run, each generated once per run and shared by every module and test
worker (support.shared).

- :func:`synthetic_dataroot`: scene-0001 and scene-0002 day, scene-0003 and scene-0004 night (in each condition one
  to train on, one to test), scene-0005 rain, 1 s each. Test modules use it directly or through the
  ``synth_nuscenes_root`` fixture.
- :func:`md4all_mini_dataroot`: a small v1.0-mini for md4all's val benchmark (``--preset ns-md4all``), whose scenes
  carry real v1.0-mini names (:data:`MD4ALL_MINI_SCENES`): scene-1077 (night, in the devkit's ``mini_train``, so
  excluded), then the devkit's ``mini_val`` scene-0103 (day, described "storm drain": md4all's substring rule labels
  it day-rain) and scene-0916 (night-clear). 0.5 s per scene (2 key frames each), camera rendered at 1/4 size.
"""

from __future__ import annotations

import functools
from pathlib import Path

from support.shared import made_once

VERSION = "v1.0-mini"
SYNTH = {"day_scenes": 2, "night_scenes": 2, "rain_scenes": 1, "seconds_per_scene": 1.0, "seed": 0}
# (name, rendering condition, description) in scene-table order; md4all's label: night-clear, day-rain, night-clear
MD4ALL_MINI_SCENES = (("scene-1077", "night", "Night, big street, bus stop, high speed"),
                      ("scene-0103", "day", "Day, storm drain, parked cars"),
                      ("scene-0916", "night", "Night, parking lot, parked cars"))
MD4ALL_MINI = {"seconds_per_scene": 0.5, "seed": 0, "render_scale": 0.25}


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


@functools.lru_cache(maxsize=1)
def md4all_mini_dataroot() -> Path:
    """Write the md4all v1.0-mini (:data:`MD4ALL_MINI_SCENES`, version :data:`VERSION`) once per test run and
    return its dataroot (``nightbench build nuscenes --preset ns-md4all`` selects scene-0103 and scene-0916)."""
    from nightbench.synth import write_nuscenes_logs

    folder = made_once("synth_nuscenes_md4all", lambda f: write_nuscenes_logs(
        f / "nuscenes", version=VERSION, scenes=MD4ALL_MINI_SCENES, progress=False, **MD4ALL_MINI))
    return folder / "nuscenes"


@functools.lru_cache(maxsize=1)
def md4all_mini_nusc():
    """The devkit's NuScenes over :func:`md4all_mini_dataroot` (loaded once)."""
    from nightbench.readers.nuscenes import open_nuscenes

    return open_nuscenes(md4all_mini_dataroot(), VERSION)


@functools.lru_cache(maxsize=1)
def md4all_mini_truth():
    """The synthetic world's analytic truth for :func:`md4all_mini_dataroot`."""
    from nightbench.synth import load_truth

    return load_truth(md4all_mini_dataroot())


# v1.0-mini's night scenes (names and descriptions as in the real v1.0-mini) and one of its day scenes, all four
# in the devkit's mini_train: with the defaults neither ns-night nor ns-day has a test scene on mini, so both build
# test-only (every key frame of the condition a test frame). "after rain" keeps scene-1094 a night scene.
MINI_NIGHT_SCENES = (("scene-0061", "day", "Parked truck, construction, intersection, turn left, following a van"),
                     ("scene-1077", "night", "Night, big street, bus stop, high speed"),
                     ("scene-1094", "night", "Night, after rain, many peds, PMD, ped with bag, jaywalker, truck, "
                                             "scooter"),
                     ("scene-1100", "night", "Night, peds in sidewalk, peds cross crosswalk, scooter, PMD, difficult "
                                             "lighting"))
MINI_NIGHT = {"seconds_per_scene": 0.5, "seed": 0, "render_scale": 0.25}


@functools.lru_cache(maxsize=1)
def mini_night_dataroot() -> Path:
    """Write the v1.0-mini of :data:`MINI_NIGHT_SCENES` (0.5 s per scene: 2 key frames each, camera rendered at
    1/4 size) once per test run and return its dataroot."""
    from nightbench.synth import write_nuscenes_logs

    folder = made_once("synth_nuscenes_mini_night", lambda f: write_nuscenes_logs(
        f / "nuscenes", version=VERSION, scenes=MINI_NIGHT_SCENES, progress=False, **MINI_NIGHT))
    return folder / "nuscenes"
