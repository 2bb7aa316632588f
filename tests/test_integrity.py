"""Verified identity: eval compares the GT maps it read (hashed from the same bytes) and the split / frame tables
with the build manifest; `nightbench verify` checks every file; `nightbench manifest` proves byte-identity of two
builds without sharing data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_nightbench, make_rnw_robotcar, sparse_gt, write_preds

from nightbench.datasets.dataset import open_dataset


@pytest.fixture
def ds(tmp_path):
    ids, _ = make_nightbench(tmp_path / "ds", n=4)
    rng = np.random.default_rng(0)
    write_preds(tmp_path / "pred", ids, [rng.uniform(1, 20, (12, 16)).astype(np.float32) for _ in ids])
    return tmp_path


def _eval(t, *extra, out="out"):
    return CliRunner().invoke(cli, ["eval", "--dataset", str(t / "ds"), "--pred", str(t / "pred"), "--protocol",
                                    "rnw-nuscenes", "--out", str(t / out), "--quiet", *extra])


def _results(t, out="out"):
    return json.loads((t / out / "results.json").read_text())


def test_clean_dataset_is_verified(ds):
    assert _eval(ds).exit_code == 0
    res = _results(ds)
    assert res["integrity"]["verified"] and not res["integrity"]["modified"]
    assert res["integrity"]["files_checked"] == 4 + 2  # 4 GT maps, frames.csv, splits/test.txt
    assert res["dataset"]["manifest_hash"] == open_dataset(ds / "ds").meta["manifest_hash"]


def _edit_gt(t):
    np.save(t / "ds" / "gt" / "f001.npy", sparse_gt(24, 32, seed=99))


def _edit_split(t):
    path = t / "ds" / "splits" / "test.txt"
    path.write_text("# edited by hand\n" + path.read_text())  # same ids, other bytes


def _edit_frames(t):
    path = t / "ds" / "frames.csv"
    path.write_text(path.read_text().replace(",10.0,", ",11.0,", 1))


def _extra_gt(t):
    np.save(t / "ds" / "gt" / "stray.npy", np.zeros((2, 2), np.float32))


@pytest.mark.parametrize("edit, first", [(_edit_gt, "gt/f001.npy (changed)"),
                                          (_edit_split, "splits/test.txt (changed)"),
                                          (_edit_frames, "frames.csv (changed)"),
                                          (_extra_gt, "gt/stray.npy (not in the manifest)")])
def test_edits_after_the_build_are_caught(ds, edit, first):
    edit(ds)
    r = _eval(ds)
    assert r.exit_code == 2 and "Traceback" not in r.output
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and line[0].startswith(f"error: {ds / 'ds'}: 1 file(s) differ from the build manifest")
    assert f"first: {first};" in line[0] and not (ds / "out").exists()
    r = _eval(ds, "--allow-modified")
    assert r.exit_code == 0, r.output
    res = _results(ds)
    integ = res["integrity"]
    assert integ["modified"] and integ["changed"] + integ["extra"] == [first.split(" ")[0]]
    recorded = open_dataset(ds / "ds").meta["manifest_hash"]
    assert integ["recorded_manifest_hash"] == recorded and res["dataset"]["manifest_hash"] != recorded


def test_identity_of_modified_data_differs_per_edit_and_compare_refuses_to_pair(ds):
    assert _eval(ds, out="clean").exit_code == 0
    _edit_gt(ds)
    assert _eval(ds, "--allow-modified", out="edited").exit_code == 0
    assert _results(ds, "clean")["dataset"]["manifest_hash"] != _results(ds, "edited")["dataset"]["manifest_hash"]
    r = CliRunner().invoke(cli, ["compare", str(ds / "clean" / "results.json"), str(ds / "edited" / "results.json")])
    assert r.exit_code == 2 and "dataset" in r.output


def test_rnw_layout_without_manifest_identity_from_the_bytes_read(tmp_path):
    ids, _ = make_rnw_robotcar(tmp_path / "ds", n=3)
    write_preds(tmp_path / "pred", ids, [np.full((320, 576), 7.0, np.float32) for _ in ids])
    r = CliRunner().invoke(cli, ["eval", "--dataset", str(tmp_path / "ds"), "--pred", str(tmp_path / "pred"),
                                 "--protocol", "rnw-robotcar", "--out", str(tmp_path / "out"), "--quiet"])
    assert r.exit_code == 0, r.output
    res = _results(tmp_path)
    assert not res["integrity"]["verified"] and "no build manifest" in res["integrity"]["reason"]
    # assembled from the hashes of the GT bytes scored equals a full re-hash of the files
    assert res["dataset"]["manifest_hash"] == open_dataset(tmp_path / "ds").manifest_hash


def test_verify_clean_and_edited(ds):
    r = CliRunner().invoke(cli, ["verify", str(ds / "ds"), "--quiet"])
    assert r.exit_code == 0 and r.output.startswith(f"ok: {ds / 'ds'}: all 10 file(s) match")
    _edit_gt(ds)
    (ds / "ds" / "images" / "seq" / "f003.png").unlink()
    r = CliRunner().invoke(cli, ["verify", str(ds / "ds"), "--quiet", "--workers", "2"])
    assert r.exit_code == 1
    assert "changed: gt/f001.npy" in r.stdout and "missing: images/seq/f003.png" in r.stdout
    assert r.stderr.strip() == (f"error: {ds / 'ds'}: differs from its build manifest (1 changed, 1 missing, 0 not "
                                "in the manifest of 9 file(s) checked)")


def test_shared_manifest_proves_a_byte_identical_rebuild(tmp_path):
    make_nightbench(tmp_path / "a", n=3)
    make_nightbench(tmp_path / "b", n=3)  # the same build, elsewhere
    make_nightbench(tmp_path / "c", n=3, levels=[7, 37, 67])  # another build: other images
    r = CliRunner().invoke(cli, ["manifest", str(tmp_path / "a"), "--out", str(tmp_path / "a.json"), "--quiet"])
    assert r.exit_code == 0, r.output
    shared = json.loads((tmp_path / "a.json").read_text())
    assert shared["format"] == "nightbench-manifest" and "dataset.json" not in shared["files"]
    assert shared["dataset"]["manifest_hash"] == open_dataset(tmp_path / "a").meta["manifest_hash"]
    assert all(set(v) == {"size", "sha256"} for v in shared["files"].values())
    assert str(tmp_path) not in (tmp_path / "a.json").read_text()  # no local paths, no data
    ok = CliRunner().invoke(cli, ["verify", str(tmp_path / "b"), "--manifest", str(tmp_path / "a.json"), "--quiet"])
    assert ok.exit_code == 0, ok.output
    bad = CliRunner().invoke(cli, ["verify", str(tmp_path / "c"), "--manifest", str(tmp_path / "a.json"), "--quiet"])
    assert bad.exit_code == 1 and "changed: images/seq/f001.png" in bad.stdout
    junk = tmp_path / "junk.json"
    junk.write_text("{}")
    r = CliRunner().invoke(cli, ["verify", str(tmp_path / "b"), "--manifest", str(junk), "--quiet"])
    assert r.exit_code == 2 and r.stderr.strip().startswith(f"error: {junk}: not a nightbench manifest")
