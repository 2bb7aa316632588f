"""One policy for the output folder of every command that writes one (synth, build, predict, eval, train): its
lock, the one meaning of ``--force`` and ``--resume``, and how a finished output is told from an unfinished one
(docs/architecture.md, "Output folders: one policy").

On disk, in the order written: the lock (``.nightbench.lock``: ``{"pid", "host"}`` of the writer) -> the state
file (``.nightbench-state.json``: what is being written, with which parameters) -> the command's files -> its
record (the marker file, written last and atomically) -> the state file deleted -> the lock deleted. A kill at any
point leaves a folder that holds an unfinished output of ours (a state file, or a record that does not say
finished) or a finished one (its record).

The rules, the same for every command (each passes the flags it has, :class:`Flags`):

- no flag: a missing or empty folder is used; anything else is refused in one line saying what is there (a
  finished output, an unfinished one of ours, or files nightbench did not write) and which flag applies;
- ``--resume``: an unfinished output of ours written with the same parameters is continued; a finished one with
  the same parameters is kept as it is (:attr:`OutputDir.kept`, a no-op the command reports); other parameters are
  refused, naming the keys that differ;
- ``--force``: what nightbench wrote is deleted and the output starts over; a folder that also holds files
  nightbench did not write is refused, so a user's files are never deleted.

:class:`OutputDir` applies them to a folder described by an :class:`OutputSpec`; the dataset builders
(``nightbench/builders/session.py``) survey their richer build state themselves and apply the same rule table,
:func:`decide`, and the same lock, :class:`DirLock`.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from nightbench.errors import NightbenchError
from nightbench.io import atomic

LOCK_NAME = ".nightbench.lock"
STATE_NAME = ".nightbench-state.json"
STATE_FORMAT = "nightbench-output-state"
TMP_SUFFIX = ".tmp"  # nightbench.io.atomic writes '.<name>.<random>.tmp' beside the target
CLEARING = "unrecorded parameters (a --force stopped before it had deleted the earlier output)"


class Kind(Enum):
    """What an output folder holds."""

    EMPTY = "nothing (missing or empty)"
    FINISHED = "a finished output of nightbench"
    UNFINISHED = "an unfinished output of nightbench"
    FOREIGN = "files nightbench did not write"


class Plan(Enum):
    """What the command does with the folder."""

    START = "write it from scratch"
    CONTINUE = "continue the unfinished output, keeping what is written"
    KEEP = "keep the finished output as it is: nothing to do"
    CLEAR = "delete what nightbench wrote, then write it from scratch"


@dataclass(frozen=True)
class Flags:
    """The two flags as one command has them: their values, and how the user types them (None: the command has no
    such flag, and its messages do not offer it; prediction, which always continues, passes ``resume=True`` with
    no ``resume_flag``)."""

    resume: bool = False
    force: bool = False
    resume_flag: str | None = "--resume"
    force_flag: str | None = "--force"


@dataclass(frozen=True)
class Found:
    """A survey of an output folder in the terms of the rules.

    ``what``: the output as messages name it ("dataset"); ``evidence``: the file that shows finished or
    unfinished (the record or the state file); ``changed``: how the output here differs from the one asked for
    ("other parameters (a, b)"), None when it is the same or cannot be compared; ``extend``: a finished output
    that differs only in parameters ``--resume`` may change, which is then continued; ``foreign``: files
    nightbench did not write (relative paths)."""

    kind: Kind
    what: str
    evidence: str = ""
    changed: str | None = None
    extend: bool = False
    foreign: tuple[str, ...] = ()


# --- the rule table -------------------------------------------------------------------------------------------
def decide(root: Path, found: Found, flags: Flags) -> Plan:
    """What to do with a folder holding ``found`` under ``flags``; a refusal is a one-line NightbenchError naming
    the folder, what is there and which flag applies."""
    if flags.resume and flags.force and flags.resume_flag and flags.force_flag:
        raise NightbenchError(f"give {flags.resume_flag} or {flags.force_flag}, not both", root)
    if found.kind is Kind.EMPTY:
        return Plan.START
    if found.kind is Kind.FOREIGN:
        raise NightbenchError(f"this folder holds files nightbench did not write (first: {found.foreign[0]}) and "
                              "no nightbench output; nightbench writes only into an empty folder or its own output: "
                              "move them away or choose another folder", root)
    if flags.force:
        if found.foreign:
            raise NightbenchError(f"{flags.force_flag} deletes only what nightbench wrote, and this folder also "
                                  f"holds files it did not write (first: {found.foreign[0]}): move them away or "
                                  "choose another folder", root)
        return Plan.CLEAR
    if found.kind is Kind.FINISHED:
        return _finished(root, found, flags)
    return _unfinished(root, found, flags)


def _finished(root: Path, found: Found, flags: Flags) -> Plan:
    head = f"a finished {found.what} is already here ({found.evidence})"
    if flags.resume and found.changed is None:
        return Plan.CONTINUE if found.extend else Plan.KEEP
    if not flags.resume:
        raise NightbenchError(f"{head}; {_offer(flags, 'to keep it as it is', force_first=True)}", root)
    keeps = f"{flags.resume_flag} keeps only the same {found.what}: " if flags.resume_flag else ""
    raise NightbenchError(f"{head}, written with {found.changed}; {keeps}{_start_over(flags)}", root)


def _unfinished(root: Path, found: Found, flags: Flags) -> Plan:
    if not flags.resume:
        raise NightbenchError(f"an unfinished {found.what} is here ({found.evidence}); "
                              f"{_offer(flags, 'to continue it')}", root)
    if found.changed is None:
        return Plan.CONTINUE
    again = "resume it" if flags.resume_flag else "run it again"
    raise NightbenchError(f"the unfinished {found.what} here used {found.changed}; {again} with the same options "
                          f"or {_start_over(flags)}", root)


def _offer(flags: Flags, resume_does: str, force_first: bool = False) -> str:
    """'use --resume to ... or --force to start over' (``force_first``: the other way round), with the flags the
    command has."""
    options = ([f"{flags.resume_flag} {resume_does}"] if flags.resume_flag else []) + \
              ([f"{flags.force_flag} to start over"] if flags.force_flag else [])
    options = options[::-1] if force_first else options
    return "use " + " or ".join(options) if options else "choose another folder"


def _start_over(flags: Flags) -> str:
    return f"use {flags.force_flag} to start over" if flags.force_flag else "choose another folder"


def differing_keys(before: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """The keys whose values differ between two parameter sets (a key missing on one side counts), sorted."""
    return sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))


def other_parameters(keys: Iterable[str]) -> str:
    """How :attr:`Found.changed` names differing parameters: ``other parameters (a, b)``."""
    return f"other parameters ({', '.join(keys)})"


def plain(parameters: Mapping[str, Any]) -> dict[str, Any]:
    """``parameters`` as JSON gives them back (tuples as lists, paths as strings), so that they compare equal to
    the ones read from a state file or record."""
    return json.loads(json.dumps(dict(parameters), default=str))


# --- the lock -------------------------------------------------------------------------------------------------
def host_name() -> str:
    """This machine's host name (``socket.gethostname()``'s value; from ``os.uname`` where there is one, so that a
    command taking a lock does not import socket)."""
    if hasattr(os, "uname"):
        return os.uname().nodename
    import socket

    return socket.gethostname()


class DirLock:
    """The lock file of an output folder, held by one process at a time: created with ``O_EXCL`` and holding the
    writer's ``{"pid", "host"}``. A lock whose pid no longer runs on this host is taken over (a killed writer left
    it); a live writer's, or one from another host (whose pid cannot be checked from here), is refused in one line
    naming the folder, the pid and the host."""

    def __init__(self, root: str | Path, name: str = LOCK_NAME):
        self.root = Path(root)
        self.path = self.root / name
        self.held = False

    def acquire(self) -> None:
        me = {"pid": os.getpid(), "host": host_name()}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = read_json_object(self.path)
                if owner and owner.get("host") == me["host"] and not _alive(owner.get("pid")):
                    self.path.unlink(missing_ok=True)  # left by a killed writer on this host
                    continue
                who = f"pid {owner.get('pid')} on {owner.get('host')}" if owner else "a process that is starting"
                raise NightbenchError(f"another nightbench process is writing into this directory ({who}); if it "
                                      f"is no longer running, delete {self.path.name}", self.root) from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return
        raise NightbenchError(f"cannot take the lock {self.path.name}", self.root)

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> DirLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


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


def read_json_object(path: Path) -> dict[str, Any] | None:
    """The JSON object in ``path``; None when it is missing, unreadable or not an object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) else None


# --- what a command writes ------------------------------------------------------------------------------------
def recorded_parameters(record: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The parameters a record was written with: its ``provenance.parameters`` (None when it has none)."""
    params = (record.get("provenance") or {}).get("parameters")
    return params if isinstance(params, dict) else None


def is_ours(record: Mapping[str, Any]) -> bool:
    """A record nightbench wrote: its provenance names a nightbench tool (a file of the same name that another
    program wrote is not taken for one)."""
    tool = (record.get("provenance") or {}).get("tool") if isinstance(record.get("provenance"), dict) else None
    return isinstance(tool, str) and tool.startswith("nightbench")


def _always(record: Mapping[str, Any]) -> bool:
    return True


Patterns = Sequence[str] | Callable[[Mapping[str, Any]], Sequence[str]]


@dataclass(frozen=True)
class OutputSpec:
    """What one command writes into its output folder: the policy's questions, answered once per command.

    ``what``: the output as messages name it ("synthetic RobotCar sequence"); ``record``: the file written last
    (relative path), whose presence (with :attr:`finished`) means the output is finished; ``owned``: glob patterns
    (``fnmatch``: ``*`` also crosses folders) of every file the command writes, or a function of the parameters
    giving them (called with this run's and the earlier run's); ``nested``: top-level folders holding another
    command's output under its own policy (eval's ``pred/``), neither counted nor deleted here; ``marks``:
    top-level entries whose presence alone shows an unfinished output of a nightbench that wrote no state file
    (it is continued without comparing parameters); ``may_change``: parameters that ``--resume`` may change, a
    finished output then being continued; ``finished``: whether a record of ours says finished;
    ``parameters_of``: the parameters a record was written with."""

    what: str
    record: str
    owned: Patterns = ()
    nested: tuple[str, ...] = ()
    marks: tuple[str, ...] = ()
    may_change: frozenset[str] = frozenset()
    finished: Callable[[Mapping[str, Any]], bool] = _always
    parameters_of: Callable[[Mapping[str, Any]], Mapping[str, Any] | None] = recorded_parameters

    def patterns(self, *parameter_sets: Mapping[str, Any] | None) -> list[str]:
        """The owned patterns for these parameter sets (None entries skipped)."""
        if not callable(self.owned):
            return list(self.owned)
        return sorted({p for params in parameter_sets if params is not None for p in self.owned(params)})


def output_files(root: Path, nested: Sequence[str] = (), skip: Sequence[str] = (LOCK_NAME,)) -> list[str]:
    """Every file (and symlink) under ``root`` as a relative POSIX path, and every empty folder as ``path/``,
    sorted: the top-level ``skip`` entries (the lock) and ``nested`` folders left out; symlinked folders are
    listed, not entered."""
    if not root.is_dir():
        return []
    out = []
    for folder, dirs, files in os.walk(root):
        here = Path(folder)
        if here == root:
            dirs[:] = [d for d in dirs if d not in nested and d not in skip]
            files = [f for f in files if f not in skip]
        elif not dirs and not files:
            out.append(here.relative_to(root).as_posix() + "/")
        links = [d for d in dirs if (here / d).is_symlink()]
        dirs[:] = [d for d in dirs if d not in links]
        out += [(here / name).relative_to(root).as_posix() for name in [*files, *links]]
    return sorted(out)


def is_temporary(rel: str) -> bool:
    """A temporary file of an atomic write (``.<name>.<random>.tmp``)."""
    name = rel.rsplit("/", 1)[-1]
    return name.startswith(".") and name.endswith(TMP_SUFFIX)


def sweep_temporary_files(root: Path, nested: Sequence[str] = ()) -> list[Path]:
    """Delete the temporary files that atomic writes leave when killed, anywhere under ``root`` but in ``nested``
    folders (another command's, which may be writing); returns them."""
    swept = [root / rel for rel in output_files(root, nested) if is_temporary(rel)]
    for p in swept:
        p.unlink(missing_ok=True)
    return swept


def survey(root: Path, spec: OutputSpec, parameters: Mapping[str, Any]) -> Found:
    """What ``root`` holds for a command described by ``spec`` that is asked to write ``parameters``."""
    files = output_files(root, spec.nested)
    if not files:
        return Found(Kind.EMPTY, spec.what)
    record = read_json_object(root / spec.record)
    record = record if record is not None and is_ours(record) else None
    state = read_json_object(root / STATE_NAME) if (root / STATE_NAME).is_file() else None
    if (root / STATE_NAME).is_file() and state is None:
        state = {}  # unreadable (a kill while it was written): ours, its parameters unknown
    if record is not None and spec.finished(record):
        kind, evidence, before = Kind.FINISHED, spec.record, spec.parameters_of(record)
    elif state is not None:
        kind, evidence, before = Kind.UNFINISHED, STATE_NAME, state.get("parameters")
    elif record is not None:
        kind, evidence, before = Kind.UNFINISHED, spec.record, spec.parameters_of(record)
    elif any((root / mark).exists() for mark in spec.marks):
        kind, evidence, before = Kind.UNFINISHED, next(m for m in spec.marks if (root / m).exists()), None
    else:
        return Found(Kind.FOREIGN, spec.what, foreign=tuple(files))
    before = before if isinstance(before, dict) else None
    patterns = spec.patterns(parameters, before)
    foreign = tuple(f for f in files if not _owned(f, spec.record, patterns))
    changed, extend = _compare(kind, before, parameters, spec.may_change, bool(state and state.get("clearing")))
    return Found(kind, spec.what, evidence, changed, extend, foreign)


def _owned(rel: str, record: str, patterns: Sequence[str]) -> bool:
    """A file of ours: the record, the state file, a temporary file, or one matching an owned pattern; an empty
    folder (``path/``) is ours when owned files may lie in it."""
    if rel.endswith("/"):
        heads = (re.split(r"[*?\[]", p, maxsplit=1)[0] for p in patterns)  # what precedes a pattern's wildcards
        return any(rel.startswith(h) or h.startswith(rel) for h in heads)
    return rel in (record, STATE_NAME) or is_temporary(rel) or any(fnmatch.fnmatchcase(rel, p) for p in patterns)


def _compare(kind: Kind, before: Mapping[str, Any] | None, now: Mapping[str, Any], may_change: frozenset[str],
             clearing: bool) -> tuple[str | None, bool]:
    """(:attr:`Found.changed`, :attr:`Found.extend`). Unknown earlier parameters: an unfinished output of a
    nightbench that recorded none is continued as it is; a finished one cannot be confirmed."""
    if clearing and kind is Kind.UNFINISHED:  # with the record still there, nothing was deleted yet
        return CLEARING, False
    if before is None:
        return (None if kind is Kind.UNFINISHED else "parameters it did not record"), False
    keys = differing_keys(before, now)
    fixed = [k for k in keys if k not in may_change]
    if fixed:
        return other_parameters(fixed), False
    return None, bool(keys) and kind is Kind.FINISHED


# --- the folder -----------------------------------------------------------------------------------------------
class OutputDir:
    """One command's output folder under the policy; a context manager that holds the lock while open.

    :meth:`check` reads the folder and applies :func:`decide` (a command may call it early, before its costly
    work); entering takes the lock, checks again and prepares the folder for :attr:`plan`: CLEAR deletes what
    nightbench wrote; START, CLEAR and CONTINUE write the state file (CONTINUE of a finished output then deletes
    its record, so that a kill leaves an unfinished one); KEEP writes nothing. The command writes its files and
    then its record through :meth:`write_record` (or writes the record itself and calls :meth:`complete`). A
    command that fails before it wrote anything but the state file leaves the folder as it found it."""

    def __init__(self, root: str | Path, spec: OutputSpec, parameters: Mapping[str, Any], flags: Flags):
        self.root = Path(root)
        self.spec = spec
        self.parameters = plain(parameters)
        self.flags = flags
        self.plan: Plan | None = None
        self.found: Found | None = None
        self._lock = DirLock(self.root)
        self._created = False

    @property
    def kept(self) -> bool:
        """``--resume`` found this very output finished: the command writes nothing and reports it."""
        return self.plan is Plan.KEEP

    @property
    def continuing(self) -> bool:
        """An unfinished output is being continued: files already written are kept."""
        return self.plan is Plan.CONTINUE

    def check(self) -> Plan:
        """The plan for the folder as it is now, or the one-line refusal; reads only."""
        if self.root.exists() and not self.root.is_dir():
            raise NightbenchError("output path exists and is not a directory", self.root)
        self.found = survey(self.root, self.spec, self.parameters)
        return decide(self.root, self.found, self.flags)

    def __enter__(self) -> OutputDir:
        self.check()  # a refused folder is not touched, not even by the lock
        self._created = not self.root.exists()
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock.acquire()
        try:
            self.plan = self.check()
            self._prepare()
        except BaseException:
            self._lock.release()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        try:
            if exc_type is not None and self.plan in (Plan.START, Plan.CLEAR):
                self._undo_start()
        finally:
            self._lock.release()
        if exc_type is not None and self._created:
            with contextlib.suppress(OSError):
                self.root.rmdir()  # only when empty

    def write_record(self, record: Mapping[str, Any]) -> None:
        """Write the record (atomically: it appears whole or not at all), last, then :meth:`complete`."""
        atomic.write_json(self.root / self.spec.record, dict(record))
        self.complete()

    def complete(self) -> None:
        """After the record is written: delete the state file (the lock goes on exit)."""
        (self.root / STATE_NAME).unlink(missing_ok=True)

    def kept_message(self) -> str:
        """The one line a command prints for :attr:`kept`."""
        return (f"{self.root}: already complete ({self.spec.record}): this {self.spec.what} was finished with the "
                "same parameters; nothing to do")

    def report_kept(self, echo: bool = True) -> bool:
        """:attr:`kept`; when it is, its one line goes to stderr (``echo``), and the command returns at once."""
        if self.kept and echo:
            print(self.kept_message(), file=sys.stderr)
        return self.kept

    # --- preparing ------------------------------------------------------------------------------------------
    def _prepare(self) -> None:
        if self.plan is Plan.KEEP:
            (self.root / STATE_NAME).unlink(missing_ok=True)  # left by a kill after the record was written
            return
        if self.plan is Plan.CLEAR:
            patterns = self.spec.patterns(self.parameters, _earlier_parameters(self.root, self.spec))
            self._write_state({"clearing": True})  # a kill while deleting is not taken for the new output
            self._clear(patterns)
        elif self.plan is Plan.CONTINUE:
            sweep_temporary_files(self.root, self.spec.nested)
        self._write_state({"parameters": self.parameters})
        if self.plan is Plan.CONTINUE and self.found is not None and self.found.kind is Kind.FINISHED:
            (self.root / self.spec.record).unlink(missing_ok=True)

    def _write_state(self, content: dict[str, Any]) -> None:
        atomic.write_json(self.root / STATE_NAME, {"format": STATE_FORMAT, "what": self.spec.what,
                                                   "record": self.spec.record, **content})

    def _clear(self, patterns: Sequence[str]) -> None:
        """Delete every file of ours (the record first), then the folders that this left empty."""
        files = [f for f in output_files(self.root, self.spec.nested) if f != STATE_NAME]
        files.sort(key=lambda f: f != self.spec.record)
        emptied: set[Path] = set()
        for rel in (f for f in files if _owned(f, self.spec.record, patterns)):
            path = self.root / rel.rstrip("/")
            if rel.endswith("/"):
                emptied.add(path)
            else:
                path.unlink(missing_ok=True)
            emptied.update(p for p in path.parents if self.root in p.parents)
        for folder in sorted(emptied, key=lambda p: -len(p.parts)):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only when empty

    def _undo_start(self) -> None:
        """A run that failed before writing anything of its own: the folder is left as it was found."""
        if output_files(self.root, self.spec.nested) == [STATE_NAME]:
            (self.root / STATE_NAME).unlink(missing_ok=True)


def _earlier_parameters(root: Path, spec: OutputSpec) -> Mapping[str, Any] | None:
    """The parameters of the output being replaced, from its record or state file (None when unknown)."""
    record = read_json_object(root / spec.record)
    if record is not None and is_ours(record):
        return spec.parameters_of(record)
    state = read_json_object(root / STATE_NAME) or {}
    params = state.get("parameters")
    return params if isinstance(params, dict) else None
