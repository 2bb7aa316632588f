"""The options both ``nightbench build`` commands share, with one meaning: where frames run, how errors and
progress are handled, and what happens to an existing OUT."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from nightbench.builders.contract import BuildSummary

_OPTIONS = [
    click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
                 help="Local worker processes."),
    click.option("--dask-scheduler", metavar="ADDRESS",
                 help="Run the frames on a running Dask scheduler (dask scheduler + dask worker, dask-jobqueue, "
                      "dask-kubernetes); every worker must see RAW and OUT at the same paths (a shared file "
                      "system). Needs the 'dist' extra."),
    click.option("--dask-local", type=click.IntRange(min=1), metavar="N",
                 help="Run the frames on a Dask LocalCluster of N worker processes on this machine."),
    click.option("--skip-bad", is_flag=True,
                 help="Record a frame that fails (skipped_frames.csv) and go on, instead of stopping."),
    click.option("--quiet", is_flag=True, help="No progress bar."),
    click.option("--resume", is_flag=True,
                 help="Continue nightbench's own interrupted build in OUT with the same options (refused when an "
                      "input changed); a finished identical build: nothing to do."),
    click.option("--force", is_flag=True,
                 help="Delete what nightbench wrote in OUT and build again; a folder holding files nightbench did "
                      "not write is refused."),
]


def build_execution_options(func: Callable) -> Callable:
    """Add the shared options; the command receives ``execution`` (an Execution), ``resume`` and ``force``."""
    @functools.wraps(func)
    def wrapper(*args, workers, dask_scheduler, dask_local, skip_bad, quiet, **kwargs):
        from nightbench.builders.runner import Execution

        execution = Execution(workers=workers, dask_scheduler=dask_scheduler, dask_local=dask_local,
                              skip_bad=skip_bad, progress=not quiet)
        return func(*args, execution=execution, **kwargs)

    for option in reversed(_OPTIONS):
        wrapper = option(wrapper)
    return wrapper


def only_option(func: Callable) -> Callable:
    """``--only test``: the test frames and their GT alone (no training images, sweeps or segments); the
    command receives ``only`` (None or "test")."""
    return click.option("--only", type=click.Choice(["test"]), default=None,
                        help="Build only the test frames and their GT (evaluation only: no training images, "
                             "sweeps or segments); the dataset records that it has no training part, and "
                             "'nightbench train' refuses it.")(func)


def echo_summary(summary: BuildSummary) -> None:
    """Print a build's summary (:meth:`BuildSummary.lines`) and, on stderr, the frames ``--skip-bad`` left out."""
    for line in summary.lines():
        click.echo(line)
    for line in summary.warnings():
        click.echo(line, err=True)
