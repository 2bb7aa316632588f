"""Fixtures shared across test modules."""

import os
import shutil

import pytest
from support import shared

# The longest files (measured with --durations): the run starts them first, so that they overlap the others
# under `make test`'s two xdist workers instead of being the tail of the run.
RUN_FIRST = ("test_train_synthetic.py", "test_demo.py", "test_build_engine.py")


def pytest_configure(config):
    shared.bind(config)
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # One core per test worker: torch (and the subprocesses tests start) would otherwise run one thread per
        # core in every worker, and the two workers' threads slow each other down.
        os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: RUN_FIRST.index(item.path.name) if item.path.name in RUN_FIRST else len(RUN_FIRST))


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op torch thread: far faster than two when the cores are shared; restored afterwards."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def module_dir(tmp_path_factory, request):
    """A temporary folder for one module's shared outputs, deleted when the module ends: training runs write
    checkpoints of 100-400 MB each, and keeping every module's until the session ends fills small disks."""
    path = tmp_path_factory.mktemp(request.module.__name__.rsplit(".", 1)[-1])
    yield path
    shutil.rmtree(path, ignore_errors=True)
