"""The output directory of one build: its lock, the no-overwrite rules, the content-keyed resume record, the
finished-frame records and the order of the finishing step.

Order on disk (docs/builders.md): lock -> build state (``.nightbench-build/resume.json``) -> frame files, each
followed by its frame record -> finishing files -> the layout's record (the marker) -> frame records deleted ->
``resume.json`` deleted -> lock deleted. A kill at any point leaves either an unfinished build that ``--resume``
completes (no reader accepts it: it has build state and no marker) or the complete dataset.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from nightbench.datasets import layouts
from nightbench.datasets.layouts import Layout
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import sha256_bytes, sha256_file

RESUME_RECORD = "resume.json"
FRAMES_DIR = "frames"


def resolved(paths: Iterable[str | Path]) -> list[str]:
    """Absolute path strings with each folder resolved once (symlinks and ``..`` of the folder; a build plans tens
    of thousands of files in a few folders, and resolving each path would cost several system calls)."""
    folders: dict[str, str] = {}
    out = []
    for p in paths:
        head, name = os.path.split(os.fspath(p))
        if head not in folders:
            folders[head] = str(Path(head or ".").resolve())
        out.append(os.path.join(folders[head], name))
    return out


def input_fingerprint(hashed: dict[str, Path], stat_only: Iterable[Path] = ()) -> dict[str, Any]:
    """What a resumed build must find unchanged: SHA-256 of the small inputs that shape every frame (calibration,
    pose logs, timestamps, split files, devkit tables), labelled, and (size, mtime in ns) of the bulk per-frame
    inputs (images, LiDAR scans), keyed by :func:`resolved` path (a relative path names the same input). Missing
    files get None; a resume accepts an input that was missing and is there now (a repaired input), and refuses any
    other change."""
    def stat(p: Path) -> list[int] | None:
        try:
            s = p.stat()
        except FileNotFoundError:
            return None
        return [s.st_size, s.st_mtime_ns]

    return {"sha256": {label: {"path": str(Path(p).resolve()), "sha256": sha256_file(p) if p.is_file() else None}
                       for label, p in sorted(hashed.items())},
            "size_mtime": {p: stat(Path(p)) for p in sorted(set(resolved(stat_only)))}}


class BuildDir:
    """One build's output directory; use as a context manager (holds the lock while open).

    ``parameters``: everything that shapes the output; ``inputs``: :func:`input_fingerprint` of the sources. A
    resume with other parameters or changed inputs is refused, naming what changed.
    """

    def __init__(self, root: str | Path, layout: Layout, *, resume: bool, force: bool, parameters: dict[str, Any],
                 inputs: dict[str, Any]):
        self.root = Path(root)
        self.layout = layout
        self.resume, self.force = resume, force
        self.record = json.loads(json.dumps({"layout": layout.name, "marker": layout.marker, "parameters": parameters,
                                             "inputs": inputs}, default=str))
        self.others: set[str] = set()  # files (and records) of the other presets' builds in a shared root
        self.already_complete = False  # --resume found this very build finished: the builder does nothing
        self.state = self.root / layouts.STATE_DIR
        self.frames_dir = self.state / FRAMES_DIR
        self._lock = self.root / layouts.LOCK_FILE

    @property
    def key(self) -> str:
        """SHA-256 of this build's layout, parameters and inputs' fingerprint. The layout's record keeps it
        (``build_key``), so a ``--resume`` of a finished build with the same key is a no-op
        (:attr:`already_complete`)."""
        return sha256_bytes(json.dumps(self.record, sort_keys=True).encode())

    @property
    def token(self) -> str:
        """Content key of this build (parameters and inputs): worker-side caches are valid for one token."""
        return self.key[:16]

    # --- opening --------------------------------------------------------------------------------------------
    def __enter__(self) -> BuildDir:
        if self.root.exists() and not self.root.is_dir():
            raise NightbenchError("output path exists and is not a directory", self.root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._acquire_lock()
        try:
            self._prepare()
        except BaseException:
            self._release_lock()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._release_lock()

    def _entries(self) -> list[Path]:
        """What this build may own in OUT: the top-level entries, or in a shared root every file that no other
        preset's record lists."""
        if not self.layout.shared_root:
            return sorted(p for p in self.root.iterdir() if p.name != layouts.LOCK_FILE)
        hidden = (layouts.LOCK_FILE, layouts.STATE_DIR)
        return sorted(p for p in self.root.rglob("*") if p.is_file() and p.relative_to(self.root).parts[0] not in
                      hidden and p.relative_to(self.root).as_posix() not in self.others)

    def _other_builds(self) -> set[str]:
        """Files of the finished builds of other presets in a shared root (their manifests and records)."""
        other_state = self.state / RESUME_RECORD
        if other_state.is_file():
            with contextlib.suppress(OSError, ValueError, AttributeError):
                marker = json.loads(other_state.read_text()).get("marker")
                if marker and marker != self.layout.marker:
                    raise NightbenchError(f"an unfinished build of another preset is in this directory (it writes "
                                          f"{marker}); finish it first with its build command and --resume",
                                          self.root)
        owned: set[str] = set()
        for record in layouts.build_records(self.root):
            if record.name == self.layout.marker:
                continue
            try:
                manifest = json.loads(record.read_text()).get("manifest") or {}
            except (OSError, ValueError, AttributeError):
                raise NightbenchError("the build record of another preset here cannot be read", record) from None
            owned |= set(manifest) | {record.name}
        return owned

    def _own_files(self) -> set[str]:
        """What this preset's earlier build wrote in a shared root: its record's manifest and the record, or (for
        an unfinished one) the files of its frame records."""
        own = {self.layout.marker}
        with contextlib.suppress(OSError, ValueError, AttributeError):
            own |= set(json.loads((self.root / self.layout.marker).read_text()).get("manifest") or {})
        for record in self.finished_frames(p.stem for p in self.frames_dir.glob("*.json")).values():
            own |= set(record.get("files") or {})
        return own

    def _prepare(self) -> None:
        if self.layout.shared_root:
            self.others = self._other_builds()
        entries = self._entries()
        marker = (self.root / self.layout.marker).is_file()
        ours = marker or (self.state / RESUME_RECORD).is_file()
        if self.force and entries and self.layout.shared_root:  # file by file: only what this preset wrote
            own = self._own_files()
            foreign = [p for p in entries if p.relative_to(self.root).as_posix() not in own]
            if foreign:
                raise NightbenchError(f"--force deletes only this preset's files in a shared root, and this one holds "
                                      f"files of another origin (first: {foreign[0].relative_to(self.root)}); "
                                      "remove them yourself or choose another output directory", self.root)
        if self.force and entries:
            if not ours:
                raise NightbenchError(f"--force deletes only a directory that nightbench wrote, and this one holds "
                                      f"files of another origin (first: {entries[0].name}); remove them yourself or "
                                      "choose another output directory", self.root)
            for p in entries:
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            if self.layout.shared_root:  # folders emptied above go too; the state folder is this build's
                shutil.rmtree(self.state, ignore_errors=True)
                for d in sorted((d for d in self.root.rglob("*") if d.is_dir()), key=lambda d: -len(d.parts)):
                    if not any(d.iterdir()):
                        d.rmdir()
            entries = []
        if entries and not self.state.is_dir() and marker:
            self._check_finished()
            return
        if entries and not self.resume:
            what = "an interrupted nightbench build" if ours else "files nightbench did not write"
            raise NightbenchError(f"output directory is not empty ({what}); use --resume to continue an interrupted "
                                  "build or --force to start over", self.root)
        if entries and not (self.state / RESUME_RECORD).is_file():
            raise NightbenchError(f"--resume continues only nightbench's own unfinished build, and this directory "
                                  f"has no build state ({layouts.STATE_DIR}/{RESUME_RECORD}; first entry: "
                                  f"{entries[0].name})", self.root)
        if entries:
            self._check_resume()
            sweep_temporary_files(self.root)
        else:
            atomic.write_json(self.state / RESUME_RECORD, self.record)

    def finished_record(self) -> dict[str, Any]:
        """The layout's record of the dataset finished here ({} when it cannot be read)."""
        try:
            record = json.loads((self.root / self.layout.marker).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return {}
        return record if isinstance(record, dict) else {}

    def already_complete_summary(self) -> dict[str, Any]:
        """What a builder returns for a ``--resume`` of a build that had finished (:attr:`already_complete`): the
        finished record, with ``already_complete: True`` and ``out``."""
        return {**self.finished_record(), "already_complete": True, "out": self.root}

    def _check_finished(self) -> None:
        """OUT holds this layout's finished dataset and no build state. ``--resume`` with the same build key (the
        same parameters and inputs) sets :attr:`already_complete`: a job re-run after a preemption succeeds
        without writing anything. Anything else is refused, naming what differs."""
        done = self.finished_record()
        if self.resume and done.get("build_key") == self.key:
            self.already_complete = True
            return
        head = f"a finished dataset is already here ({self.layout.marker})"
        if not self.resume:
            raise NightbenchError(f"{head}; use --force to rebuild it", self.root)
        old = (done.get("provenance") or {}).get("parameters") or {}
        new = self.record["parameters"]
        changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if changed:
            why = f"other parameters ({', '.join(changed)})"
        elif done.get("build_key"):
            why = "other inputs (a raw file, table or split file changed since: content, size or modification time)"
        else:
            why = "a nightbench that recorded no build key, so it cannot be compared"
        raise NightbenchError(f"{head}, built with {why}; --resume continues or confirms only the same build: use "
                              "--force to rebuild it", self.root)

    def _check_resume(self) -> None:
        path = self.state / RESUME_RECORD
        try:
            before = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            before = {}
        if not isinstance(before, dict) or before.get("layout") != self.record["layout"]:
            raise NightbenchError("the interrupted build here wrote another layout or its resume record is damaged; "
                                  "use --force to start over", self.root)
        for kind in ("sha256", "size_mtime"):
            old_in = (before.get("inputs") or {}).get(kind) or {}
            new_in = self.record["inputs"][kind]
            for key in sorted(set(old_in) & set(new_in)):  # a file in one plan only: other parameters, below
                old_v, new_v = old_in[key], new_in[key]
                if old_v != new_v and not _repaired(old_v, new_v):
                    entry = new_v or old_v
                    name = entry["path"] if kind == "sha256" else key
                    how = "its SHA-256" if kind == "sha256" else "its size or modification time"
                    raise NightbenchError(f"this input changed since the interrupted build started ({how} differs); "
                                          "the frames written so far would mix two builds: use --force to start "
                                          "over", name)
        old, new = before.get("parameters") or {}, self.record["parameters"]
        changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if changed:
            raise NightbenchError(f"the interrupted build here used other parameters ({', '.join(changed)}); "
                                  "resume it with the same options or use --force to start over", self.root)

    # --- frame records --------------------------------------------------------------------------------------
    def finished_frames(self, keys: Iterable[str]) -> dict[str, dict]:
        """The frame records (``{"record", "files"}``) of frames a previous run finished."""
        out = {}
        for key in keys:
            path = self.frames_dir / f"{key}.json"
            if path.is_file():
                with contextlib.suppress(OSError, UnicodeDecodeError, json.JSONDecodeError):
                    out[key] = json.loads(path.read_text())
        return out

    # --- finishing ------------------------------------------------------------------------------------------
    def complete(self) -> None:
        """After the layout's record is written: delete the frame records, then the resume record, then the
        state folder (the lock goes on exit)."""
        sweep_temporary_files(self.root)
        shutil.rmtree(self.frames_dir, ignore_errors=True)
        (self.state / RESUME_RECORD).unlink(missing_ok=True)
        shutil.rmtree(self.state, ignore_errors=True)

    # --- lock -----------------------------------------------------------------------------------------------
    def _acquire_lock(self) -> None:
        me = {"pid": os.getpid(), "host": socket.gethostname()}
        for _ in range(2):
            try:
                fd = os.open(self._lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = _read_owner(self._lock)
                if owner and owner.get("host") == me["host"] and not _alive(owner.get("pid")):
                    self._lock.unlink(missing_ok=True)  # left by a killed build on this host
                    continue
                who = f"pid {owner.get('pid')} on {owner.get('host')}" if owner else "a process that is starting"
                raise NightbenchError(f"another build is writing into this directory ({who}); if it is no longer "
                                      f"running, delete {layouts.LOCK_FILE}", self.root) from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self._owned = True
            return
        raise NightbenchError(f"cannot take the lock {layouts.LOCK_FILE}", self.root)

    def _release_lock(self) -> None:
        if getattr(self, "_owned", False):
            self._lock.unlink(missing_ok=True)
            self._owned = False


def sweep_temporary_files(root: Path) -> list[Path]:
    """Delete the temporary files that atomic writes leave when killed (``.<name>.<random>.tmp``, any suffix
    before it) anywhere under ``root``; returns them."""
    swept = [p for p in root.rglob(f".*{layouts.TMP_SUFFIX}") if p.is_file()]
    for p in swept:
        p.unlink(missing_ok=True)
    return swept


def _repaired(old: object, new: object) -> bool:
    """An input that was missing when the build started and is there now: no finished frame read it (its frame
    failed), so supplying it is a repair, not a change."""
    def absent(v: object) -> bool:
        return v is None or (isinstance(v, dict) and v.get("sha256") is None)

    return absent(old) and not absent(new)


def _read_owner(path: Path) -> dict | None:
    try:
        owner = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return owner if isinstance(owner, dict) else None


def _alive(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
