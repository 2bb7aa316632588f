"""The nightbench dataset layout round-trips through DatasetWriter and open_dataset; layouts are detected."""

import json
from pathlib import Path

import numpy as np
import pytest

from nightbench.datasets import open_dataset
from nightbench.datasets.writer import DatasetWriter
from nightbench.errors import NightbenchError


def _write_tiny(root):
    root = Path(root)
    root.mkdir(parents=True)
    w = DatasetWriter(root)
    frames = []
    for k, split in enumerate(["train", "train", "train", "test"]):
        fid = str(1000 + k)
        w.write_image(f"images/seq/{fid}.png", np.full((8, 12, 3), 10 * k, np.uint8))
        gt = ""
        if split == "test":
            gt = f"gt/{fid}.npy"
            w.write_npy(gt, np.full((8, 12), 5.0, np.float32))
        frames.append(dict(id=fid, sequence="seq", timestamp=1000 + k, image=f"images/seq/{fid}.png", width=12,
                           height=8, fx=10.0, fy=10.0, cx=6.0, cy=4.0, segment=0 if split == "train" else -1,
                           split=split, gt=gt))
    splits = {s: [f["id"] for f in frames if f["split"] == s] for s in ("train", "test")}
    return w.finish_nightbench(name="tiny", kind="robotcar", tool="test", parameters={"a": 1}, frames=frames,
                               splits=splits, extra={"train_crop": None})


def test_round_trip(tmp_path):
    meta = _write_tiny(tmp_path / "ds")
    ds = open_dataset(tmp_path / "ds")
    assert ds.layout == "nightbench" and ds.kind == "robotcar" and ds.name == "tiny"
    assert ds.split_ids("test") == ["1003"]
    assert [f.id for f in ds.train_segments()[0]] == ["1000", "1001", "1002"]
    assert ds.load_gt("1003").shape == (8, 12)
    assert ds.load_image("1001").shape == (8, 12, 3)
    np.testing.assert_allclose(ds.frame("1000").K, [[10, 0, 6], [0, 10, 4], [0, 0, 1]])
    assert ds.manifest_hash == meta["manifest_hash"]
    on_disk = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert set(on_disk["manifest"]) >= {"frames.csv", "gt/1003.npy", "splits/test.txt"}


def test_rebuild_is_byte_identical(tmp_path):
    a = _write_tiny(tmp_path / "a")
    b = _write_tiny(tmp_path / "b")
    assert a["manifest_hash"] == b["manifest_hash"]
    assert (tmp_path / "a" / "dataset.json").read_bytes() == (tmp_path / "b" / "dataset.json").read_bytes()
    # the manifest reuses the hashes of the bytes written: they equal the files read back
    from nightbench.io.hashing import sha256_file

    assert a["manifest"] == {rel: sha256_file(tmp_path / "a" / rel) for rel in a["manifest"]}


def test_rnw_layouts_detected(tmp_path):
    rc = tmp_path / "rc"
    (rc / "depth").mkdir(parents=True)
    (rc / "test_split.txt").write_text("123\n456\n")
    np.save(rc / "depth" / "123_depth.npy", np.ones((4, 4), np.float32))
    ds = open_dataset(rc)
    assert ds.layout == "rnw-robotcar" and ds.split_ids("test") == ["123", "456"]
    assert ds.load_gt("123").shape == (4, 4)
    with pytest.raises(NightbenchError, match="456_depth.npy: ground-truth file is missing"):
        ds.load_gt("456")
    assert ds.name == "rc"  # a third-party download is named after its directory
    (rc / "nightbench_provenance.json").write_text('{"name": "rc-night", "manifest_hash": "abc"}')
    ds = open_dataset(rc)
    assert ds.name == "rc-night" and ds.manifest_hash == "abc"  # a nightbench build carries its record

    ns = tmp_path / "ns"
    (ns / "splits").mkdir(parents=True)
    (ns / "test" / "gt").mkdir(parents=True)
    (ns / "splits" / "night_test_split.txt").write_text("a__CAM_FRONT__1\n")
    (ns / "splits" / "day_test_split.txt").write_text("b__CAM_FRONT__2\n")
    ds = open_dataset(ns)
    assert ds.layout == "rnw-nuscenes"
    assert ds.split_ids("night_test") == ["a__CAM_FRONT__1"]
    with pytest.raises(NightbenchError, match="ambiguous"):
        ds.split_ids("test")


def test_neither_layout_and_corrupt_gt(tmp_path):
    with pytest.raises(NightbenchError, match="not a dataset"):
        open_dataset(tmp_path)
    with pytest.raises(NightbenchError, match="does not exist"):
        open_dataset(tmp_path / "missing")
    _write_tiny(tmp_path / "ds")
    (tmp_path / "ds" / "gt" / "1003.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(NightbenchError, match="cannot read depth map"):
        open_dataset(tmp_path / "ds").load_gt("1003")


def test_corrupt_frame_table_is_a_one_line_error(tmp_path):
    root = tmp_path / "ds"
    _write_tiny(root)
    table = root / "frames.csv"
    header, first, *rest = table.read_text().splitlines()
    fields = first.split(",")
    fields[header.split(",").index("width")] = "wide"
    table.write_text("\n".join([header, ",".join(fields), *rest]) + "\n")
    with pytest.raises(NightbenchError, match=r"frames.csv: line 2: a non-number in a number column"):
        open_dataset(root)
    table.write_text("id,sequence\n1,s\n")
    with pytest.raises(NightbenchError, match=r"frame table lacks column\(s\) timestamp, image"):
        open_dataset(root)
    table.write_bytes(b"\xff\xfe")
    with pytest.raises(NightbenchError, match="frame table is not UTF-8 text"):
        open_dataset(root)


def test_relative_output_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    meta = _write_tiny("rel")
    assert "frames.csv" in meta["manifest"]
    assert open_dataset("rel").manifest_hash == meta["manifest_hash"]
