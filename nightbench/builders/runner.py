"""The frame runner of both builders: per-frame jobs -> executor -> results, with one resume scheme, one progress
bar and one error policy.

A builder plans its frames, then hands ``work(context, payload) -> (record, files)`` and its jobs to
:func:`run_frames`. ``work`` is a module-level function (so it pickles by reference); ``context`` is small and
picklable, and each worker process loads whatever heavy state it needs from it once (cached per build token).
Each job writes its files atomically through a ``DatasetWriter(root, durable=False)``
(:class:`~nightbench.datasets.writer.DatasetWriter`; the paths it returns are relative to ``root``, the build's
folder) and returns only small results (statistics and the SHA-256 of the files it wrote). After a chunk of jobs the
worker fsyncs the chunk's files at once, then writes their frame records: a frame record means that its files are on
disk, and no job waits for the disk after every file.

Executors (:class:`Execution`): this process (``workers=1``), a pool of forked local processes (``workers>1``), or
Dask: ``dask_local=N`` (a ``LocalCluster`` of N worker processes) or ``dask_scheduler=ADDRESS`` (any running
``distributed`` scheduler: ``dask scheduler`` + ``dask worker``, dask-jobqueue, dask-kubernetes). Dask workers
read the raw logs and write the output through a shared file system, so paths must be the same on every worker.
A worker lost mid-build has its tasks re-run by Dask; a re-run frame rewrites the same bytes.
"""

from __future__ import annotations

import logging
import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nightbench.builders.session import BuildDir
from nightbench.errors import NightbenchError
from nightbench.io import atomic

Work = Callable[[Any, Any], tuple[dict, dict]]


@dataclass(frozen=True)
class Execution:
    """Where and how frames run: ``workers`` local processes, or a Dask cluster (``dask_local`` worker
    processes on this machine, or a running scheduler at ``dask_scheduler``); ``skip_bad`` records a frame's
    error and goes on instead of stopping; ``progress`` shows a bar on stderr."""

    workers: int = 1
    dask_scheduler: str | None = None
    dask_local: int | None = None
    skip_bad: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if self.dask_scheduler and self.dask_local:
            raise NightbenchError("give either --dask-scheduler or --dask-local, not both")
        if self.workers < 1 or (self.dask_local is not None and self.dask_local < 1):
            raise NightbenchError("--workers and --dask-local need at least 1 worker")

    @property
    def uses_dask(self) -> bool:
        return bool(self.dask_scheduler or self.dask_local)

    def check_reachable(self) -> None:
        """Connect to ``dask_scheduler`` once and hang up: builders call this before they touch OUT, so that an
        unreachable scheduler leaves nothing behind (the frame runner connects again for the frames)."""
        if self.dask_scheduler:
            _connect(self.dask_scheduler).close()


@dataclass
class FrameResults:
    """``records``: key -> the frame's record; ``errors``: key -> 'path: message' (``skip_bad`` only);
    ``hashes``: relative path -> SHA-256 of each file written in this run."""

    records: dict[str, dict]
    errors: dict[str, str]
    hashes: dict[str, str]


def run_frames(work: Work, context: Any, jobs: list[tuple[str, Any]], build: BuildDir, execution: Execution,
               desc: str = "frames") -> FrameResults:
    """Run every job whose frame record is missing (frames a killed run finished are kept), in ``execution``."""
    from tqdm import tqdm

    done = build.finished_frames(key for key, _ in jobs) if build.resume else {}
    todo = [(key, payload) for key, payload in jobs if key not in done]
    results = FrameResults({k: v["record"] for k, v in done.items()}, {}, {})
    bar = tqdm(total=len(jobs), initial=len(done), desc=desc, unit="frame", leave=False, dynamic_ncols=True,
               disable=None if execution.progress else True)
    try:
        for out, errors in _completed(execution, work, context, todo, str(build.root), str(build.frames_dir)):
            for key, (record, files) in out.items():
                results.records[key] = record
                results.hashes.update(files)
            for key, message, path in errors:
                if not execution.skip_bad:
                    raise NightbenchError(message, path)
                results.errors[key] = str(NightbenchError(message, path))
            bar.update(len(out) + len(errors))
    finally:
        bar.close()
    return results


def run_chunk(work: Work, context: Any, chunk: list[tuple[str, Any]], root: str, records_dir: str
              ) -> tuple[dict[str, tuple[dict, dict]], list[tuple[str, str, str | None]]]:
    """Worker side: run a few jobs, make their files durable, then save their frame records (also when a job
    raises, e.g. Ctrl-C: the frames done before it are kept). A NightbenchError of one frame comes back as
    ``(key, message, path)``; anything else fails the task."""
    out, errors = {}, []
    try:
        for key, payload in chunk:
            try:
                out[key] = work(context, payload)
            except NightbenchError as exc:
                errors.append((key, exc.message, None if exc.path is None else str(exc.path)))
    finally:
        atomic.make_durable(Path(root) / rel for _, files in out.values() for rel in files)
        for key, (record, files) in out.items():  # a record lost in a crash only means its frame runs again
            atomic.write_json(Path(records_dir) / f"{key}.json", {"record": record, "files": files}, durable=False)
    return out, errors


def _chunks(jobs: list, workers: int) -> list[list]:
    size = max(1, min(8, len(jobs) // (4 * max(1, workers))))
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


def _completed(execution: Execution, work: Work, context: Any, jobs: list, root: str, records_dir: str
               ) -> Iterator[tuple]:
    """Results of :func:`run_chunk` over the jobs, as they complete."""
    if not jobs:
        return
    if execution.uses_dask:
        yield from _dask_completed(execution, work, context, jobs, root, records_dir)
    elif execution.workers <= 1 or len(jobs) == 1:
        for chunk in _chunks(jobs, 1):
            yield run_chunk(work, context, chunk, root, records_dir)
    else:
        # Forked workers inherit what the parent loaded for planning (the worker caches), so they start at once.
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=execution.workers, mp_context=ctx) as pool:
            pending = {pool.submit(run_chunk, work, context, c, root, records_dir)
                       for c in _chunks(jobs, execution.workers)}
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        yield fut.result()
            finally:
                for fut in pending:
                    fut.cancel()


CONNECT_TIMEOUT_S = 20.0


def _distributed():
    try:
        import distributed
    except ImportError:
        raise NightbenchError("--dask-scheduler / --dask-local need Dask: pip install 'nightbench[dist]'") from None
    return distributed


def _connect(address: str):
    """A ``distributed.Client`` of the scheduler at ``address``; a one-line error when it does not answer."""
    try:
        return _distributed().Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        raise NightbenchError(f"cannot reach the Dask scheduler ({type(exc).__name__}: {exc})", address) from None


def _dask_completed(execution: Execution, work: Work, context: Any, jobs: list, root: str, records_dir: str
                    ) -> Iterator[tuple]:
    distributed = _distributed()
    cluster = None
    if execution.dask_local:
        cluster = distributed.LocalCluster(n_workers=execution.dask_local, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    else:
        client = _connect(execution.dask_scheduler)
    futures = []
    try:
        n = execution.dask_local or max(1, len(client.scheduler_info().get("workers", {})))
        futures = [client.submit(run_chunk, work, context, chunk, root, records_dir, pure=False, retries=1)
                   for chunk in _chunks(jobs, n)]
        for fut in distributed.as_completed(futures):
            yield fut.result()
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()
