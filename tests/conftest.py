"""Fixtures shared across test modules."""

import shutil

import pytest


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
