"""The frame runner's durability order: frame jobs write without an fsync per file, and a chunk's files are all
fsynced (with their folders) before the first of its frame records is written, so a record always means that the
frame's files are on disk."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from nightbench.builders import runner
from nightbench.datasets.writer import DatasetWriter
from nightbench.errors import NightbenchError


def _work(root: str, name: str) -> tuple[dict, dict]:
    if name == "bad":
        raise NightbenchError("damaged input", "raw/bad.bin")
    writer = DatasetWriter(root, durable=False)
    writer.write_bytes(f"images/{name}.png", name.encode() * 1000)
    writer.write_bytes(f"gt/{name}.npy", name.encode())
    return {"id": name}, writer.hashes


def _logged_fsyncs(monkeypatch) -> list[str]:
    log: list[str] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        log.append("fsync " + os.readlink(f"/proc/self/fd/{fd}"))
        return real_fsync(fd)

    def replace(src, dst):
        log.append(f"rename {dst}")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return log


def test_a_chunks_files_are_durable_before_its_records(tmp_path, monkeypatch):
    root, records = tmp_path / "out", tmp_path / "out" / "state"
    records.mkdir(parents=True)
    log = _logged_fsyncs(monkeypatch)
    out, errors = runner.run_chunk(_work, str(root), [("a", "a"), ("bad", "bad"), ("b", "b")], str(root),
                                   str(records))
    assert sorted(out) == ["a", "b"] and [e[0] for e in errors] == ["bad"]
    files = [str(root / rel) for rel in ("images/a.png", "gt/a.npy", "images/b.png", "gt/b.npy")]
    first_record = next(i for i, e in enumerate(log) if e.startswith("rename") and e.endswith(".json"))
    before = log[:first_record]
    # every data file renamed into place, and only then fsynced (no fsync while the jobs ran) with its folder
    assert [e for e in before if e.startswith("rename")] == [f"rename {f}" for f in files]
    assert [e for e in before if e.startswith("fsync")] == [f"fsync {f}" for f in files] + [
        f"fsync {root / 'gt'}", f"fsync {root / 'images'}"]
    assert before.index(f"fsync {files[0]}") > before.index(f"rename {files[-1]}")
    assert sorted(p.name for p in records.iterdir()) == ["a.json", "b.json"]


def test_an_interrupted_chunk_keeps_the_frames_done_before(tmp_path, monkeypatch):
    root, records = tmp_path / "out", tmp_path / "out" / "state"
    records.mkdir(parents=True)

    def work(ctx, name):
        if name == "c":
            raise KeyboardInterrupt
        return _work(ctx, name)

    log = _logged_fsyncs(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        runner.run_chunk(work, str(root), [("a", "a"), ("b", "b"), ("c", "c")], str(root), str(records))
    assert sorted(p.name for p in records.iterdir()) == ["a.json", "b.json"]
    assert f"fsync {root / 'images' / 'b.png'}" in log
    assert not Path(root / "images" / "c.png").exists()
