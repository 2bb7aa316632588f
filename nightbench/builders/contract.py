"""The contract every builder implements, and the one summary every build returns.

A builder is four steps (:class:`Builder`): ``plan()`` reads the raw logs' tables and decides every frame (no
image or scan is decoded) -> ``PlannedBuild.jobs``, one per frame -> ``work(context, job)`` writes one frame in any
worker process -> ``finish(build, frames)`` assembles the splits from the frames' records and writes the layout's
tables and its record last; ``summarize(record, root)`` then reads the build's :class:`BuildSummary` off that record
alone, so a build and a ``--resume`` that finds it finished report the same. :func:`run_build` drives the steps in
that order around the build folder (:class:`~nightbench.builders.session.BuildDir`: lock, resume, no-overwrite
rules) and the frame runner (:func:`~nightbench.builders.runner.run_frames`: local processes or Dask), so a new
builder writes only its steps and the CLI prints every build the same way (:meth:`BuildSummary.lines`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from nightbench.builders.runner import Execution, FrameResults, Work, run_frames
from nightbench.builders.session import BuildDir
from nightbench.datasets.layouts import Layout


@dataclass(frozen=True)
class PlannedBuild:
    """What :meth:`Builder.plan` decides: the dataset folder and its layout, every parameter that shapes the
    output (the provenance; a ``--resume`` must match them), the inputs' fingerprint
    (:func:`~nightbench.builders.session.input_fingerprint`), and the frame jobs as ``(key, job)`` (the key names
    the frame's record, so a resumed build skips finished frames)."""

    out: Path
    layout: Layout
    parameters: dict[str, Any]
    inputs: dict[str, Any]
    jobs: list[tuple[str, Any]]
    desc: str = "frames"  # the progress bar's label


class Builder(Protocol):
    """One benchmark's builder (RobotCar: :class:`~nightbench.builders.robotcar.build.RobotCarBuilder`, nuScenes:
    :class:`~nightbench.builders.nuscenes.build.NuScenesBuilder`)."""

    #: Worker: ``work(context, job) -> (record, files)``, a module-level function (it pickles by reference); it
    #: writes one frame through a ``DatasetWriter(root, durable=False)`` and returns the frame's small record and
    #: the SHA-256 of each file written (relative path -> hash).
    work: Work

    def plan(self) -> PlannedBuild:
        """Read the inputs and decide every frame; nothing is written."""

    def start(self, build: BuildDir) -> Any:
        """The build folder is open: check it against the plan and return the small, picklable ``context`` every
        job's ``work`` receives."""

    def finish(self, build: BuildDir, frames: FrameResults) -> None:
        """Assemble the splits from the frames' records, write the layout's tables and its record (last)."""

    def summarize(self, record: dict[str, Any], root: Path) -> BuildSummary:
        """The summary of the dataset at ``root`` from its layout's record alone."""


@dataclass(frozen=True)
class BuildSummary:
    """What every build returns and the CLI prints (:meth:`lines`).

    ``source``: what the frames came from ("sequence 2014-12-16-18-44-24", "v1.0-mini"); ``train_groups``: how the
    training frames are grouped ("2 segments (10 static frames removed)", "3 training scenes"); ``test_notes``: the
    facts about the test frames the headline adds in brackets; ``sizes``: the image sizes, when the builder
    resizes; ``details``: the further lines (selection counts, GT summary); ``skipped``: frame key -> error of
    each frame ``--skip-bad`` left out, listed in ``skipped_file`` (relative to ``out``); ``record``: the layout's
    record as written (``dataset.json`` or RNW's build record)."""

    out: Path
    name: str
    layout: str
    source: str
    train_frames: int
    test_frames: int
    manifest_hash: str
    record: dict[str, Any] = field(repr=False)
    training_part: bool = True
    train_groups: str = ""
    test_notes: tuple[str, ...] = ()
    sizes: str = ""
    details: tuple[str, ...] = ()
    skipped: dict[str, str] = field(default_factory=dict)
    skipped_file: str = ""
    already_complete: bool = False

    def lines(self) -> list[str]:
        """The terminal summary: the headline, then the details; an already complete build is one line."""
        h = self.manifest_hash[:12]
        if self.already_complete:
            return [f"{self.out}: already complete ({self.name}, manifest {h}): this build finished with the same "
                    "parameters and inputs; nothing to do"]
        notes = f" ({'; '.join(self.test_notes)})" if self.test_notes else ""
        sizes = f"; {self.sizes}" if self.sizes else ""
        head = f"{self.out}: {self.name} ({self.layout} layout), {self.source}"
        if self.training_part:
            head += (f": {self.train_frames} training frames in {self.train_groups}, {self.test_frames} test "
                     f"frames{notes}{sizes}; manifest {h}")
        else:
            head += f", test frames only: {self.test_frames} test frames{notes}{sizes}; no training part; manifest {h}"
        return [head, *self.details]

    def warnings(self) -> list[str]:
        """Lines for stderr: the frames ``--skip-bad`` left out and where they are listed."""
        if not self.skipped:
            return []
        return [f"skipped {len(self.skipped)} bad frame(s), listed in {self.skipped_file}"]


def plural(n: int, noun: str) -> str:
    """``n`` and ``noun``, with an s unless ``n`` is 1: "1 segment", "3 training scenes"."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def run_build(builder: Builder, execution: Execution, *, resume: bool, force: bool) -> BuildSummary:
    """Plan, open the build folder, run every unfinished frame job in ``execution``, finish, then mark the build
    complete (the order docs/builders.md gives). A ``resume`` of the same build, already finished, writes nothing
    and returns the summary of what is there (``already_complete``)."""
    planned = builder.plan()
    execution.check_reachable()  # before OUT is touched: an unreachable scheduler leaves nothing behind
    with BuildDir(planned.out, planned.layout, resume=resume, force=force, parameters=planned.parameters,
                  inputs=planned.inputs) as build:
        if build.already_complete:
            return replace(builder.summarize(build.finished_record(), build.root), already_complete=True)
        context = builder.start(build)
        frames = run_frames(builder.work, context, planned.jobs, build, execution, desc=planned.desc)
        builder.finish(build, frames)
        summary = builder.summarize(build.finished_record(), build.root)  # what a later --resume would report
        build.complete()
    return summary
