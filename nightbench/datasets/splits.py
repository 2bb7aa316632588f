"""Read, write and convert split files: the RNW code's published formats and nightbench's own. The one parser
of every split format, used by the builders, the reader and ``nightbench splits import-rnw``.

RNW formats (see ../shared/reference/README.md):

- RobotCar ``train_split.txt``: a ``#`` header, one ``<timestamp> <chunk>`` line per training frame, runs of
  continuous frames separated by lines of dashes. ``test_split.txt``: one image timestamp per line.
- nuScenes ``{day,night}_train_split.txt``: one scene token per line; ``{day,night}_test_split.txt``: one
  CAM_FRONT image basename (no ``.jpg``) per line.

nightbench's split format (what ``nightbench splits import-rnw`` writes): one id per line in ``<name>.txt``; a
RobotCar train split also gets ``<name>_segments.csv`` (id, segment, chunk), keeping the run boundaries; a
``splits.json`` beside them records provenance and the SHA-256 of every source file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import sha256_file
from nightbench.io.structured import read_text
from nightbench.provenance import provenance


@dataclass(frozen=True)
class RobotCarSplit:
    """Timestamps (int, microseconds) in file order, each with its chunk (0 if absent) and run number."""

    path: Path
    timestamps: list[int]
    chunks: list[int]
    runs: list[int]


def _is_dash_line(line: str) -> bool:
    return len(line) >= 3 and set(line) <= {"-"}


def read_robotcar_split(path: str | Path, allow_empty: bool = False) -> RobotCarSplit:
    """Parse an RNW RobotCar split file (train or test format) or a nightbench id-per-line file.

    ``#`` lines are comments, dash lines start a new run; every other line starts with an integer timestamp.
    Duplicated timestamps are an error, and so is an empty file unless ``allow_empty``.
    """
    path = Path(path)
    text = read_text(path, "split file")
    ts, chunks, runs = [], [], []
    run = 0
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if _is_dash_line(line):
            run += 1
            continue
        parts = line.split()
        try:
            t = int(parts[0])
            chunk = int(parts[1]) if len(parts) > 1 else 0
        except ValueError:
            raise NightbenchError(f"line {lineno} is not '<timestamp> [<chunk>]' (a RobotCar split): "
                                  f"{line[:60]!r}", path) from None
        ts.append(t)
        chunks.append(chunk)
        runs.append(run)
    if not ts and not allow_empty:
        raise NightbenchError("split file lists no timestamps", path)
    if len(set(ts)) != len(ts):
        seen: set[int] = set()
        dup = next(t for t in ts if t in seen or seen.add(t))
        raise NightbenchError(f"timestamp {dup} is listed twice", path)
    return RobotCarSplit(path, ts, chunks, runs)


def format_rnw_train_split(sequence: str, runs: list[list[tuple[int, int]]]) -> str:
    """RNW's train_split.txt text: ``#`` header, ``<t> <chunk>`` lines, a dash line between runs."""
    lines = [f"# train split of {sequence} data set, written by nightbench (static frames removed)."]
    for i, run in enumerate(runs):
        if i:
            lines.append("-" * 30)
        lines.extend(f"{t} {c}" for t, c in run)
    return "\n".join(lines) + "\n"


def format_rnw_test_split(timestamps: list[int]) -> str:
    """RNW's test_split.txt text: one timestamp per line."""
    return "".join(f"{t}\n" for t in timestamps)


def numbered_ids(path: str | Path, what: str = "split file") -> list[tuple[int, str]]:
    """``(line number, first field)`` of every non-empty line that is not a ``#`` comment: the entries of an
    id-per-line file (nuScenes scene tokens or names, image basenames, nightbench splits)."""
    out = []
    for lineno, line in enumerate(read_text(Path(path), what).splitlines(), 1):
        text = line.strip()
        if text and not text.startswith("#"):
            out.append((lineno, text.split()[0]))
    return out


def read_id_lines(path: str | Path, what: str = "split file", allow_empty: bool = False) -> list[str]:
    """The ids of an id-per-line file (:func:`numbered_ids`); an empty file is an error unless ``allow_empty``, a
    repeated id always."""
    path = Path(path)
    ids = [i for _, i in numbered_ids(path, what)]
    if not ids and not allow_empty:
        raise NightbenchError(f"{what} lists nothing", path)
    if len(set(ids)) != len(ids):
        raise NightbenchError("an id is listed twice", path)
    return ids


def import_rnw(rnw_dir: str | Path, out: str | Path, force: bool = False) -> dict:
    """Convert the published RNW split directory (``robotcar/<sequence>/``, ``nuscenes/``) into nightbench's
    split format under ``out``; returns the ``splits.json`` content (counts per split, source hashes)."""
    rnw_dir, out = Path(rnw_dir), Path(out)
    if not rnw_dir.is_dir():
        raise NightbenchError("RNW split directory does not exist", rnw_dir)
    if (out / "splits.json").exists() and not force:
        raise NightbenchError("splits were already imported here (splits.json); use --force to redo it", out)
    counts: dict[str, int] = {}
    sources: dict[str, str] = {}
    found = False
    for seq_dir in sorted((rnw_dir / "robotcar").glob("*")) if (rnw_dir / "robotcar").is_dir() else []:
        if not seq_dir.is_dir():
            continue
        for name in ("train", "test"):
            f = seq_dir / f"{name}_split.txt"
            if not f.is_file():
                continue
            found = True
            split = read_robotcar_split(f)
            dest = out / "robotcar" / seq_dir.name
            atomic.write_text(dest / f"{name}.txt", "".join(f"{t}\n" for t in split.timestamps))
            if name == "train":
                atomic.write_text(dest / "train_segments.csv", "id,segment,chunk\n" + "".join(
                    f"{t},{r},{c}\n" for t, r, c in zip(split.timestamps, split.runs, split.chunks)))
            key = f"robotcar/{seq_dir.name}/{name}"
            counts[key] = len(split.timestamps)
            sources[f.relative_to(rnw_dir).as_posix()] = sha256_file(f)
    ns = rnw_dir / "nuscenes"
    for f in sorted(ns.glob("*_split.txt")) if ns.is_dir() else []:
        found = True
        stem = f.name[: -len("_split.txt")]  # e.g. night_test
        ids = read_id_lines(f)
        name = f"{stem}_scenes" if stem.endswith("_train") else stem
        atomic.write_text(out / "nuscenes" / f"{name}.txt", "".join(f"{i}\n" for i in ids))
        counts[f"nuscenes/{name}"] = len(ids)
        sources[f.relative_to(rnw_dir).as_posix()] = sha256_file(f)
    if not found:
        raise NightbenchError("no RNW split files found (expected robotcar/<sequence>/*_split.txt or "
                              "nuscenes/*_split.txt)", rnw_dir)
    meta = {"format": "nightbench-splits", "format_version": 1,
            "provenance": provenance("nightbench splits import-rnw", {}),
            "counts": counts, "sources": sources}
    atomic.write_json(out / "splits.json", meta)
    return meta
