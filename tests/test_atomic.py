"""Atomic writes: complete files with normal permissions, nothing left behind on failure."""

import os
import stat

import numpy as np
import pytest

from nightbench.io import atomic


def test_written_file_permissions_follow_umask(tmp_path):
    atomic.write_text(tmp_path / "a.txt", "hello")
    mode = stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask
    assert (tmp_path / "a.txt").read_text() == "hello"


def test_failure_keeps_old_file_and_leaves_no_temp(tmp_path):
    target = tmp_path / "x.npy"
    atomic.write_npy(target, np.arange(3))
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise RuntimeError("interrupted")
    np.testing.assert_array_equal(np.load(target), np.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.npy"]


def test_json_is_sorted_and_reproducible(tmp_path):
    atomic.write_json(tmp_path / "a.json", {"b": np.float32(1.5), "a": [np.int64(2)]})
    assert (tmp_path / "a.json").read_text() == '{\n  "a": [\n    2\n  ],\n  "b": 1.5\n}\n'
