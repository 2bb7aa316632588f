"""Session-scoped synthetic-world fixtures shared by the synth tests (import the fixture names you use).

Small on purpose: 16 stereo frames per RobotCar sequence (day and night in one ROOT, about 30 s of LMS and INS
logs in all), and three 0.5 s nuScenes scenes (day, night, rain).
"""

from __future__ import annotations

import pytest

from nightbench.synth import write_nuscenes_logs, write_robotcar_logs

RC_FRAMES = 16


@pytest.fixture(scope="session")
def synth_robotcar_root(tmp_path_factory):
    """A RobotCar ROOT with the day (2014-12-09-13-21-02) and night (2014-12-16-18-44-24) sequences, seed 0."""
    root = tmp_path_factory.mktemp("synth_robotcar")
    write_robotcar_logs(root, night=False, frames=RC_FRAMES, seed=0, progress=False)
    write_robotcar_logs(root, night=True, frames=RC_FRAMES, seed=0, progress=False)
    return root


@pytest.fixture(scope="session")
def synth_nuscenes_root(tmp_path_factory):
    """A v1.0-mini dataroot: scene-0001 day, scene-0002 night, scene-0003 rain, 2 key frames each."""
    root = tmp_path_factory.mktemp("synth_nuscenes")
    write_nuscenes_logs(root, version="v1.0-mini", day_scenes=1, night_scenes=1, rain_scenes=1,
                        seconds_per_scene=0.5, seed=0, progress=False)
    return root
