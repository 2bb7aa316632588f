"""The one owner of every on-disk layout: file paths, finishing markers and build-state names, used by the
builders (writing) and the reader (detecting and reading) alike. See docs/dataset_layout.md.

Three layouts:
- ``nightbench``: ``dataset.json`` (written last) + ``frames.csv`` + ``images/`` + ``gt/`` + ``splits/``.
- ``rnw-robotcar``: what RNW's ``datasets/robot_car.py`` reads: ``rgb/<t>.png``, ``depth/<t>_depth.npy``,
  ``intrinsic.npy``, ``train_split.txt``, ``test_split.txt``; nightbench's record ``nightbench_provenance.json`` last.
- ``rnw-nuscenes``: what RNW's ``datasets/nuscenes.py`` reads: ``sequences/<scene>/``, ``test/{color,gt}/``,
  ``splits/<condition>_{train,test}_split.txt``; nightbench's record ``nightbench_build_<condition>.json`` last, one
  per preset: RNW reads day and night from one root, so ns-day and ns-night can be built into the same folder, each
  record's manifest covering that preset's files.

While a build runs, its directory holds the lock file and the build-state folder (resume record, finished-frame
records). Both are hidden, so no manifest covers them; a directory with build state and no marker is an unfinished
build that no reader accepts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

LOCK_FILE = ".nightbench-build.lock"
STATE_DIR = ".nightbench-build"
TMP_SUFFIX = ".tmp"  # nightbench.io.atomic writes '.<name>.<random>.tmp' beside the target


@dataclass(frozen=True)
class Layout:
    """A layout's name, the finishing record written last, and the ``format`` key that record carries."""

    name: str
    marker: str
    record_format: str
    shared_root: bool = False  # several builds (presets) share the folder, each owning the files of its record


NIGHTBENCH = Layout("nightbench", "dataset.json", "nightbench-dataset")
RNW_ROBOTCAR = Layout("rnw-robotcar", "nightbench_provenance.json", "nightbench-rnw-robotcar")
RNW_NUSCENES_PREFIX = "nightbench_build_"


def rnw_nuscenes(condition: str) -> Layout:
    """RNW's nuScenes layout for one preset's condition (``night`` / ``day``): its record is
    ``nightbench_build_<condition>.json``."""
    return Layout("rnw-nuscenes", f"{RNW_NUSCENES_PREFIX}{condition}.json", "nightbench-rnw-build", shared_root=True)


def is_marker(name: str) -> bool:
    """True for a layout record's file name (no manifest covers records: they name the output's paths)."""
    return name in (NIGHTBENCH.marker, RNW_ROBOTCAR.marker) or (name.startswith(RNW_NUSCENES_PREFIX)
                                                                and name.endswith(".json"))


def build_records(root: Path) -> list[Path]:
    """The layout records in ``root`` (RNW's nuScenes layout may hold one per preset), sorted."""
    return sorted(p for p in root.glob("*.json") if is_marker(p.name) and p.is_file()) if root.is_dir() else []


def ns_gt_stats(condition: str) -> str:
    """The GT report of one preset in RNW's nuScenes layout (two presets can share the root)."""
    return f"gt_stats_{condition}.csv"


def ns_skipped(condition: str) -> str:
    """The list of frames ``--skip-bad`` left out, of one preset in RNW's nuScenes layout."""
    return f"skipped_frames_{condition}.csv"

# --- nightbench's layout -------------------------------------------------------------------------------------
FRAMES_CSV = "frames.csv"
FRAME_COLUMNS = ["id", "sequence", "timestamp", "image", "width", "height",
                 "fx", "fy", "cx", "cy", "segment", "split", "gt"]
# Optional columns of frames.csv: written only when a frame has a value, so tables without them stay as they were.
# ``condition``: the frame's condition label (e.g. ``night-rain``), which protocols with condition groups pool by.
OPTIONAL_FRAME_COLUMNS = ["condition"]
GT_STATS_CSV = "gt_stats.csv"
SKIPPED_CSV = "skipped_frames.csv"


NB_IMAGE_DIR, NB_GT_DIR, SPLITS_DIR = "images", "gt", "splits"


def nightbench_image(sequence: str, frame_id: str, ext: str) -> str:
    return f"{NB_IMAGE_DIR}/{sequence}/{frame_id}.{ext}"


def nightbench_gt(frame_id: str) -> str:
    return f"{NB_GT_DIR}/{frame_id}.npy"


def nightbench_split(name: str) -> str:
    return f"{SPLITS_DIR}/{name}.txt"


# --- RNW's RobotCar layout (one folder per sequence) ----------------------------------------------------------
RC_INTRINSIC = "intrinsic.npy"
RC_TRAIN_SPLIT = "train_split.txt"
RC_TEST_SPLIT = "test_split.txt"
RC_IMAGE_DIR, RC_GT_DIR, RC_GT_SUFFIX = "rgb", "depth", "_depth.npy"


def rc_image(t: int | str) -> str:
    return f"{RC_IMAGE_DIR}/{t}.png"


def rc_gt(t: int | str) -> str:
    return f"{RC_GT_DIR}/{t}{RC_GT_SUFFIX}"


# --- RNW's nuScenes layout ------------------------------------------------------------------------------------
NS_TEST_COLOR, NS_TEST_GT = "test/color", "test/gt"


def ns_test_image(frame_id: str) -> str:
    return f"{NS_TEST_COLOR}/{frame_id}.jpg"


def ns_test_gt(frame_id: str) -> str:
    return f"{NS_TEST_GT}/{frame_id}.npy"


def ns_train_image(scene_token: str, frame_id: str) -> str:
    return f"sequences/{scene_token}/{frame_id}.jpg"


def ns_intrinsic(scene_token: str) -> str:
    return f"sequences/{scene_token}/intrinsic.npy"


def ns_file_list(scene_token: str) -> str:
    return f"sequences/{scene_token}/file_list.txt"


def ns_split(condition: str, part: str) -> str:
    """``splits/<condition>_<part>_split.txt``, part ``train`` (scene tokens) or ``test`` (image basenames)."""
    return f"{SPLITS_DIR}/{condition}_{part}_split.txt"


# Top-level entries that the builders write in a layout of their own folder (besides the records and the GT packs,
# ``gtpack.pack_name``): with the records' manifests and the frame records they tell a build's files from a user's
# (``--force`` deletes only those). A builder that writes a new top-level name adds it here.
BUILD_ENTRIES = (FRAMES_CSV, GT_STATS_CSV, SKIPPED_CSV, SPLITS_DIR, NB_IMAGE_DIR, NB_GT_DIR, RC_INTRINSIC,
                 RC_TRAIN_SPLIT, RC_TEST_SPLIT, RC_IMAGE_DIR, RC_GT_DIR)


# --- detection and file lists ---------------------------------------------------------------------------------
def detect(root: Path) -> str | None:
    """The layout name of a dataset directory, from its files (a finished nightbench build, or RNW's layouts made
    elsewhere): ``nightbench``, ``rnw-robotcar``, ``rnw-nuscenes``, or None."""
    if (root / NIGHTBENCH.marker).is_file():
        return NIGHTBENCH.name
    if (root / RC_TEST_SPLIT).is_file() and (root / RC_GT_DIR).is_dir():
        return RNW_ROBOTCAR.name
    if (root / SPLITS_DIR).is_dir() and list((root / SPLITS_DIR).glob("*_split.txt")) and (root / "test").is_dir():
        return "rnw-nuscenes"
    return None


def unfinished_build(root: Path) -> bool:
    """True for a directory where a nightbench build started and has not written its record yet (its resume record
    names that record)."""
    resume = root / STATE_DIR / "resume.json"
    if not resume.is_file():
        return False
    try:
        marker = json.loads(resume.read_text())["marker"]
    except (OSError, ValueError, KeyError, TypeError):
        return True
    return not (root / str(marker)).is_file()


def data_files(root: Path) -> list[str]:
    """Every file of a dataset that a manifest covers, relative POSIX paths, sorted: records, hidden files and
    folders (the lock, the build state, temporary files) excluded."""
    out = []
    for p in root.rglob("*"):
        rel = p.relative_to(root)
        if p.is_file() and not is_marker(p.name) and not any(part.startswith(".") for part in rel.parts):
            out.append(rel.as_posix())
    return sorted(out)
