"""Synthetic-world fixtures shared by the synth tests, made once per test run (import the fixture names you use).

Small on purpose: 16 stereo frames per RobotCar sequence (day and night in one ROOT, about 30 s of LMS and INS
logs in all); nuScenes is the session's one dataroot of ``support.nuscenes`` (day, two night, rain scenes).
"""

from __future__ import annotations

import pytest

from nightbench.synth import write_robotcar_logs
from support.nuscenes import synthetic_dataroot
from support.shared import made_once

RC_FRAMES = 16


@pytest.fixture(scope="session")
def synth_robotcar_root():
    """A RobotCar ROOT with the day (2014-12-09-13-21-02) and night (2014-12-16-18-44-24) sequences, seed 0,
    written once per test run."""
    def write(root):
        write_robotcar_logs(root, night=False, frames=RC_FRAMES, seed=0, progress=False)
        write_robotcar_logs(root, night=True, frames=RC_FRAMES, seed=0, progress=False)

    return made_once("synth_robotcar", write)


@pytest.fixture(scope="session")
def synth_nuscenes_root():
    """The shared v1.0-mini dataroot (support.nuscenes): scene-0001-0002 day, 0003-0004 night, 0005 rain."""
    return synthetic_dataroot()
