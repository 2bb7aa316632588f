"""Which raw RobotCar files a build reads, and which download chunks hold them.

The RobotCar site serves each sequence in chunks: every line of ``stereo.timestamps`` and ``lms_front.timestamps``
is ``<timestamp> <chunk>``, the chunk being the download that holds that image or scan. A build reads only

- the images of the frames it builds (training and test frames),
- the front-LMS scans within +-window of its test frames (the GT),
- the pose log rows covering those times (``gps/ins.csv`` / ``vo/vo.csv``: one file, not chunked),

so a partial download serves every build whose files it holds (e.g. ``--only test`` needs only the test frames'
chunks). :func:`raw_needs` lists these files, their chunks, which of them are absent, and how many listed files
outside them are absent too (a partial download: not an error). Nothing here opens an image or a scan: it lists
the two folders once.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nightbench.builders.robotcar.sequence import RobotCarSequence


def scans_within(lms_t: np.ndarray, t_img: np.ndarray, window_s: float) -> np.ndarray:
    """Mask (S,) of the scans ``lms_t`` (int64 us, sorted) with ``|t_scan - t|<= window_s`` for some ``t`` of
    ``t_img`` (int64 us): the union of the test frames' GT windows, in one pass."""
    w = int(round(window_s * 1e6))
    t_img = np.asarray(t_img, dtype=np.int64)
    lo = np.searchsorted(lms_t, t_img - w, side="left")
    hi = np.searchsorted(lms_t, t_img + w, side="right")
    edges = np.zeros(len(lms_t) + 1, dtype=np.int64)
    np.add.at(edges, lo, 1)
    np.add.at(edges, hi, -1)
    return np.cumsum(edges[:-1]) > 0


def absent_files(folder: Path, listed_t: np.ndarray, suffix: str) -> np.ndarray:
    """Mask (N,) of the timestamps ``listed_t`` whose file ``folder/<t><suffix>`` does not exist (one directory
    listing; a missing folder: every file absent)."""
    try:
        names = os.listdir(folder)
    except (FileNotFoundError, NotADirectoryError):
        return np.ones(len(listed_t), dtype=bool)
    stems = [n[: -len(suffix)] for n in names if n.endswith(suffix)]
    present = np.asarray([int(s) for s in stems if s.isascii() and s.isdigit()], dtype=np.int64)
    return ~np.isin(np.asarray(listed_t, dtype=np.int64), present)


@dataclass(frozen=True)
class FileSet:
    """One kind of raw file (images or LMS scans) of one sequence: ``needed`` (N,) bool over the timestamps file's
    lines, ``absent`` (N,) bool (no file on disk), ``t`` (N,) int64 us and ``chunk`` (N,) int64."""

    t: np.ndarray
    chunk: np.ndarray
    needed: np.ndarray
    absent: np.ndarray

    def as_dict(self) -> dict:
        """Counts and chunks: ``needed`` files, their ``chunks`` (sorted), the needed ones ``missing``, and the
        ``absent_not_needed`` ones (listed, absent, not read by this build)."""
        return {"needed": int(self.needed.sum()),
                "chunks": sorted(int(c) for c in np.unique(self.chunk[self.needed])),
                "missing": int((self.needed & self.absent).sum()),
                "absent_not_needed": int((~self.needed & self.absent).sum())}


@dataclass(frozen=True)
class RawNeeds:
    """The raw files one sequence's build reads: ``images`` (stereo/left) and ``scans`` (lms_front)."""

    sequence: str
    images: FileSet
    scans: FileSet

    def as_dict(self) -> dict:
        return {"images": self.images.as_dict(), "lidar_scans": self.scans.as_dict()}


def raw_needs(seq: RobotCarSequence, image_t: np.ndarray, test_t: np.ndarray, window_s: float) -> RawNeeds:
    """The raw files of a build of ``seq``: the images ``image_t`` (int64 us, the frames built) and the LMS scans
    within +-``window_s`` s of the test frames ``test_t`` (int64 us)."""
    images = FileSet(seq.stereo_t, seq.stereo_chunk, np.isin(seq.stereo_t, np.asarray(image_t, dtype=np.int64)),
                     absent_files(seq.image_path(0).parent, seq.stereo_t, ".png"))
    scans = FileSet(seq.lms_t, seq.lms_chunk, scans_within(seq.lms_t, test_t, window_s),
                    absent_files(Path(seq.scan_dir), seq.lms_t, ".bin"))
    return RawNeeds(seq.name, images, scans)
