"""A real Dask cluster on localhost for the build-engine tests: ``dask scheduler`` and ``dask worker`` started as
separate processes (as a user starts them by hand or through dask-jobqueue), and a worker plugin that kills the
worker running a build's second frame task, once, to prove that a lost worker's frames are re-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin

SUPPORT_PARENT = Path(__file__).resolve().parents[1]  # tests/: workers import this module as support.dask_cluster


def _dask_cli() -> str:
    exe = Path(sys.executable).with_name("dask")
    return str(exe) if exe.is_file() else "dask"


@contextmanager
def local_cluster(tmp: Path, workers: int = 2):
    """Yield the scheduler's address; ``workers`` worker processes (one thread each, with nannies)."""
    scheduler_file = tmp / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(SUPPORT_PARENT),
                                                                      os.environ.get("PYTHONPATH")]))}
    log = open(tmp / "dask.log", "w")
    procs = [subprocess.Popen([_dask_cli(), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(scheduler_file)], stdout=log, stderr=log, env=env)]
    try:
        deadline = time.time() + 60
        while not scheduler_file.is_file() and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        for i in range(workers):
            procs.append(subprocess.Popen([_dask_cli(), "worker", address, "--nthreads", "1", "--name", f"w{i}",
                                           "--no-dashboard", "--local-directory", str(tmp / f"w{i}")],
                                          stdout=log, stderr=log, env=env))
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(workers, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


class KillSecondTask(WorkerPlugin):
    """Kills (SIGKILL) the worker process that starts executing a frame task after another one started, once per
    ``flag`` file; the nanny restarts the worker and the scheduler re-runs the lost task elsewhere."""

    name = "nightbench-kill-second-task"

    def __init__(self, flag: str):
        self.flag = flag

    def transition(self, key, start, finish, **kwargs) -> None:
        if finish != "executing" or "run_chunk" not in str(key):
            return
        started = Path(self.flag + ".started")
        if not started.exists():
            started.touch()
            return
        try:
            os.close(os.open(self.flag, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return
        os.kill(os.getpid(), signal.SIGKILL)
