"""The output directory of one build: the content-keyed resume record, the finished-frame records, the
shared-root presets and the order of the finishing step. Its lock and its refusal rules are the one output-folder
policy of every command (:mod:`nightbench.io.outdir`): this module surveys the build state and applies that
module's rule table and lock.

Order on disk (docs/builders.md): lock -> build state (``.nightbench-build/resume.json``) -> frame files, each
followed by its frame record -> finishing files -> the layout's record (the marker) -> frame records deleted ->
``resume.json`` deleted -> lock deleted. A kill at any point leaves either an unfinished build that ``--resume``
completes (no reader accepts it: it has build state and no marker) or the complete dataset.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import shutil
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

from nightbench.datasets import gtpack, layouts
from nightbench.datasets.layouts import Layout
from nightbench.errors import NightbenchError
from nightbench.io import atomic, outdir
from nightbench.io.hashing import sha256_bytes, sha256_file
from nightbench.io.outdir import DirLock, Flags, Found, Kind, Plan

RESUME_RECORD = "resume.json"
FRAMES_DIR = "frames"
WHAT = "dataset"  # how the policy's messages name a build's output
BUILD_ENTRIES = (*layouts.BUILD_ENTRIES, gtpack.pack_name("*"))  # what a build writes at the top of its folder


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
        self._lock = DirLock(self.root, layouts.LOCK_FILE)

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
        self._lock.acquire()
        try:
            self._prepare()
        except BaseException:
            self._lock.release()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._lock.release()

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
        """What this preset's earlier build wrote: its record's manifest and the record, or (for an unfinished
        one) the files of its frame records."""
        own = {self.layout.marker}
        with contextlib.suppress(OSError, ValueError, AttributeError):
            own |= set(json.loads((self.root / self.layout.marker).read_text()).get("manifest") or {})
        for record in self.finished_frames(p.stem for p in self.frames_dir.glob("*.json")).values():
            own |= set(record.get("files") or {})
        return own

    def _prepare(self) -> None:
        """Survey OUT and act on the policy's plan: KEEP (``--resume`` of this very build, finished), CONTINUE
        (after the inputs' check), CLEAR (``--force``) then START."""
        if self.layout.shared_root:
            self.others = self._other_builds()
        entries = self._entries()
        plan = outdir.decide(self.root, self._survey(entries), Flags(resume=self.resume, force=self.force))
        if plan is Plan.KEEP:
            self.already_complete = True
        elif plan is Plan.CONTINUE:
            sweep_temporary_files(self.root)
        else:
            if plan is Plan.CLEAR:
                self._clear(entries)
            atomic.write_json(self.state / RESUME_RECORD, self.record)

    def _survey(self, entries: list[Path]) -> Found:
        """What OUT holds, in the policy's terms: build state (unfinished, compared with its resume record), this
        layout's record (finished, compared by build key) or neither (files nightbench did not write)."""
        if not entries:
            return Found(Kind.EMPTY, WHAT)
        if (self.state / RESUME_RECORD).is_file():
            found = Found(Kind.UNFINISHED, WHAT, f"{layouts.STATE_DIR}/{RESUME_RECORD}", self._resume_changes())
        elif (self.root / self.layout.marker).is_file():
            found = Found(Kind.FINISHED, WHAT, self.layout.marker, self._finished_changes())
        else:
            return Found(Kind.FOREIGN, WHAT, foreign=(entries[0].relative_to(self.root).as_posix(),))
        return replace(found, foreign=self._foreign(entries)) if self.force else found

    def _foreign(self, entries: list[Path]) -> tuple[str, ...]:
        """The entries of OUT that no build of this preset wrote: in a shared root file by file (the record's
        manifest, the frame records), else the top-level entries that are no build's."""
        own = self._own_files()
        if self.layout.shared_root:
            return tuple(rel for rel in (p.relative_to(self.root).as_posix() for p in entries) if rel not in own)
        names = {rel.split("/", 1)[0] for rel in own}
        return tuple(p.name for p in entries if not (p.name.startswith(".") or p.name in names or
                                                     layouts.is_marker(p.name) or
                                                     any(fnmatch.fnmatchcase(p.name, e) for e in BUILD_ENTRIES)))

    def _clear(self, entries: list[Path]) -> None:
        """``--force``: delete what this build wrote (in a shared root file by file: only this preset's)."""
        for p in entries:
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        if self.layout.shared_root:  # folders emptied above go too; the state folder is this build's
            shutil.rmtree(self.state, ignore_errors=True)
            for d in sorted((d for d in self.root.rglob("*") if d.is_dir()), key=lambda d: -len(d.parts)):
                if not any(d.iterdir()):
                    d.rmdir()

    def finished_record(self) -> dict[str, Any]:
        """The layout's record of the dataset finished here ({} when it cannot be read)."""
        return outdir.read_json_object(self.root / self.layout.marker) or {}

    def _finished_changes(self) -> str | None:
        """How the dataset finished here differs from this build (:attr:`Found.changed`): None for the same build
        key (the same parameters and inputs, so that a ``--resume`` of a job re-run after a preemption succeeds
        without writing anything), else what differs."""
        done = self.finished_record()
        if done.get("build_key") == self.key:
            return None
        old = (done.get("provenance") or {}).get("parameters") or {}
        changed = outdir.differing_keys(old, self.record["parameters"])
        if changed:
            return outdir.other_parameters(changed)
        if done.get("build_key"):
            return "other inputs (a raw file, table or split file changed since: content, size or modification time)"
        return "a nightbench that recorded no build key, so it cannot be compared"

    def _resume_changes(self) -> str | None:
        """How the interrupted build here differs from this one in layout or parameters (None: the same). A
        ``--resume`` whose inputs changed is refused here, naming the file (before the parameters: a changed split
        file changes both)."""
        before = outdir.read_json_object(self.state / RESUME_RECORD)
        if before is None or before.get("layout") != self.record["layout"]:
            return "another layout (or its resume record is damaged)"
        if self.resume and not self.force:
            self._check_inputs(before)
        changed = outdir.differing_keys(before.get("parameters") or {}, self.record["parameters"])
        return outdir.other_parameters(changed) if changed else None

    def _check_inputs(self, before: dict[str, Any]) -> None:
        """Refuse a resume whose inputs changed since the interrupted build started, naming the file."""
        for kind in ("sha256", "size_mtime"):
            old_in = (before.get("inputs") or {}).get(kind) or {}
            new_in = self.record["inputs"][kind]
            for key in sorted(set(old_in) & set(new_in)):  # a file in one plan only: other parameters, before
                old_v, new_v = old_in[key], new_in[key]
                if old_v != new_v and not _repaired(old_v, new_v):
                    entry = new_v or old_v
                    name = entry["path"] if kind == "sha256" else key
                    how = "its SHA-256" if kind == "sha256" else "its size or modification time"
                    raise NightbenchError(f"this input changed since the interrupted build started ({how} differs); "
                                          "the frames written so far would mix two builds: use --force to start "
                                          "over", name)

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


def sweep_temporary_files(root: Path) -> list[Path]:
    """Delete the temporary files that atomic writes leave when killed (``.<name>.<random>.tmp``) anywhere under
    ``root``; returns them (:func:`nightbench.io.outdir.sweep_temporary_files`)."""
    return outdir.sweep_temporary_files(root)


def _repaired(old: object, new: object) -> bool:
    """An input that was missing when the build started and is there now: no finished frame read it (its frame
    failed), so supplying it is a repair, not a change."""
    def absent(v: object) -> bool:
        return v is None or (isinstance(v, dict) and v.get("sha256") is None)

    return absent(old) and not absent(new)

