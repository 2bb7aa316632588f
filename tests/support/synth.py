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


# md4all's RobotCar test set (rc-md4all) built once per run from the shared ROOT, for any module that scores it.
MD4ALL_TEST_FRAMES = (12, 3, 14)  # stereo frame numbers listed in each sequence's <sequence>_test.txt, in this order
MD4ALL_SPLITS = "md4all_splits"  # the split files' folder, beside the dataset


def md4all_robotcar_dataset(synth_root):
    """The rc-md4all dataset (nightbench layout: day-clear frames, then night-clear) built once per run from the
    shared synthetic ROOT (``synth_robotcar_root``), with md4all split files written beside it
    (``<folder>/md4all_splits/<sequence>_test.txt``, ``MD4ALL_TEST_FRAMES`` of each sequence as ``<t> <chunk>``
    lines). Returns the dataset folder.

    md4all's recipe except for the pose source: the synthetic VO log spans only the 16 images (about 1 s), short of
    the +-4 s LiDAR window, so the build uses the INS log (``pose="ins"``), with md4all's sdk-legacy pose snapping,
    +-4 s window and GT rules. Training frames: nightbench's selection with the thresholds of the synthetic world's
    other tests (it crawls around its stop)."""
    from nightbench.builders.robotcar import BuildOptions, build_robotcar
    from nightbench.builders.robotcar.md4all import SEQUENCES, split_file
    from nightbench.builders.robotcar.selection import SelectionParams
    from nightbench.builders.runner import Execution
    from nightbench.readers.robotcar import read_timestamps

    def make(folder):
        splits = folder / MD4ALL_SPLITS
        splits.mkdir()
        for name in SEQUENCES:
            t, chunk = read_timestamps(synth_root / name / "stereo.timestamps")
            split_file(splits, name).write_text("".join(f"{t[i]} {chunk[i]}\n" for i in MD4ALL_TEST_FRAMES))
        build_robotcar(BuildOptions(raw=synth_root, calib=synth_root, out=folder / "ds", preset="rc-md4all",
                                    pose="ins", md4all_splits=splits, execution=Execution(progress=False),
                                    selection=SelectionParams(min_speed=0.02, gap_s=0.05, min_gt_points=1000)))

    return made_once("rc_md4all", make) / "ds"


@pytest.fixture(scope="session")
def md4all_robotcar_root(synth_robotcar_root):
    """The session's rc-md4all dataset folder (:func:`md4all_robotcar_dataset`)."""
    return md4all_robotcar_dataset(synth_robotcar_root)
