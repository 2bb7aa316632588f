"""The sparse GT pack and the one-pass evaluation: a pack holds exactly the non-zero GT of each frame, is byte-
identical when made again, and eval scores the same numbers (every metric, every per-image row) with and without it,
with 1 and 2 workers, for nightbench's layout and for RNW layouts made elsewhere; a changed GT file is a one-line
error; several protocols in one pass equal separate runs; eval imports none of pandas, matplotlib, torch, the devkit."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_nightbench, make_rnw_nuscenes, sparse_gt, write_preds

from nightbench.datasets.gtpack import SparseGT, pack_name, read_pack
from nightbench.errors import NightbenchError
from nightbench.metrics.eval_run import run_eval, run_eval_many
from nightbench.metrics.evaluate import frame_rules, scoring_of
from nightbench.metrics.pack import pack_dataset
from nightbench.protocols import load_protocol

PROTOCOLS = ["rnw-nuscenes@1", "md4all-nuscenes@2", "md4all-nuscenes-metric@2", "steps-nuscenes@1"]


def comparable(res) -> dict:
    """results.json without what names the run rather than the numbers (the GT source, provenance, paths)."""
    return {k: v for k, v in res.data.items() if k not in ("gt_source", "provenance", "predictions")}


@pytest.fixture()
def packed(tmp_path):
    gts = [sparse_gt(90, 160, seed=k, hi=70.0) for k in range(6)]
    gts[2][gts[2] > 0] = 1e-6  # an image without a valid GT pixel under every protocol here
    ids, gts = make_nightbench(tmp_path / "ds", gts=gts, levels=[10 * k for k in range(6)])
    rng = np.random.default_rng(3)
    write_preds(tmp_path / "pred", ids, [rng.uniform(1, 60, (45, 80)).astype(np.float32) for _ in ids])
    return tmp_path, ids, gts


def test_pack_holds_the_nonzero_gt_and_is_byte_identical_when_made_again(packed):
    tmp, ids, gts = packed
    [path] = pack_dataset(tmp / "ds", progress=False)
    assert path == tmp / "ds" / pack_name("test")
    first = path.read_bytes()
    pack = read_pack(path)
    assert pack.ids == ids
    for fid, gt in zip(ids, gts):
        s = pack.frame(fid)
        dense = SparseGT.from_dense(gt)
        assert s.shape == gt.shape and np.array_equal(s.pixels, dense.pixels) and np.array_equal(s.depths,
                                                                                                dense.depths)
        assert np.array_equal(s.pixels, np.flatnonzero(gt))
    hashes = pack.file_hashes()
    from nightbench.io.hashing import sha256_file

    assert hashes == {f"gt/{i}.npy": sha256_file(tmp / "ds" / "gt" / f"{i}.npy") for i in ids}
    pack_dataset(tmp / "ds", progress=False)
    assert path.read_bytes() == first


@pytest.mark.parametrize("workers", [1, 2, 3])  # 3: this process and two pool processes share the chunks
def test_scores_are_identical_with_and_without_the_pack(packed, workers):
    tmp, ids, _ = packed
    files = run_eval_many(tmp / "ds", PROTOCOLS, pred=tmp / "pred", out_dir=tmp / "files", progress=False,
                          workers=workers)
    pack_dataset(tmp / "ds", progress=False)
    with_pack = run_eval_many(tmp / "ds", PROTOCOLS, pred=tmp / "pred", out_dir=tmp / "pack", progress=False,
                              workers=workers)
    for a, b in zip(files, with_pack):
        assert a.data["gt_source"] == {"kind": "files"} and b.data["gt_source"]["kind"] == "pack"
        assert comparable(a) == comparable(b)
        assert a.per_image().path.read_bytes() == b.per_image().path.read_bytes()
        assert b.data["integrity"]["verified"] and not b.data["integrity"]["modified"]
    assert files[0].counts["images_without_valid_gt"] == 1
    no_pack = run_eval(tmp / "ds", PROTOCOLS[0], pred=tmp / "pred", out_dir=tmp / "nopack", progress=False,
                       pack=False)
    assert no_pack.data["gt_source"] == {"kind": "files"} and comparable(no_pack) == comparable(files[0])


def test_several_protocols_in_one_pass_equal_separate_runs(packed):
    """Each protocol's results equal its own run; protocols whose frame rules are equal (rnw-nuscenes@1 and
    steps-nuscenes@1 differ only in how stacked rows are paired) are scored once in the pass."""
    tmp, ids, _ = packed
    protos = [load_protocol(p) for p in PROTOCOLS]
    scoring = scoring_of(protos, "depth", None, None)
    assert [p.id for p in scoring.protocols] == PROTOCOLS[:3] and scoring.slots == (0, 1, 2, 0)
    assert frame_rules(protos[1]) != frame_rules(protos[2])  # median-scaled and metric md4all differ
    together = run_eval_many(tmp / "ds", PROTOCOLS, pred=tmp / "pred", out_dir=tmp / "all", progress=False)
    assert [r.out_dir.name for r in together] == [p.replace("@", "_v") for p in PROTOCOLS]
    for proto, res in zip(PROTOCOLS, together):
        alone = run_eval(tmp / "ds", proto, pred=tmp / "pred", out_dir=tmp / proto, progress=False)
        assert comparable(alone) == comparable(res)
        assert alone.per_image().path.read_bytes() == res.per_image().path.read_bytes()


def test_a_dataset_made_elsewhere_packed_to_another_folder_scores_the_same(tmp_path):
    ids, gts = make_rnw_nuscenes(tmp_path / "rnw", n=3)
    rng = np.random.default_rng(0)
    write_preds(tmp_path / "pred", ids, [rng.uniform(1, 60, (384, 768)).astype(np.float32) for _ in ids])
    plain = run_eval(tmp_path / "rnw", "rnw-nuscenes", pred=tmp_path / "pred", split="night_test",
                     out_dir=tmp_path / "a", progress=False)
    out = CliRunner().invoke(cli, ["pack", str(tmp_path / "rnw"), "--out", str(tmp_path / "packs"), "--quiet"])
    assert out.exit_code == 0 and "gt_pack_night_test.npz" in out.output
    assert not (tmp_path / "rnw" / "gt_pack_night_test.npz").exists()  # the dataset is left as it was
    packed = run_eval(tmp_path / "rnw", "rnw-nuscenes", pred=tmp_path / "pred", split="night_test",
                      out_dir=tmp_path / "b", progress=False, pack=tmp_path / "packs")
    assert packed.data["gt_source"]["kind"] == "pack" and comparable(plain) == comparable(packed)
    assert plain.per_image().path.read_bytes() == packed.per_image().path.read_bytes()  # luminance too
    assert packed.dataset["manifest_hash"] == plain.dataset["manifest_hash"]  # the GT hashes come from the pack


def test_a_gt_file_changed_after_packing_is_a_one_line_error(packed):
    tmp, ids, gts = packed
    pack_dataset(tmp / "ds", progress=False)
    target = tmp / "ds" / "gt" / f"{ids[1]}.npy"
    np.save(target, gts[1] * 2)
    os.utime(target, ns=(os.stat(target).st_atime_ns, os.stat(tmp / "ds" / pack_name("test")).st_mtime_ns + 10**9))
    with pytest.raises(NightbenchError, match=r"f001.npy: this GT file changed after gt_pack_test.npz was written "
                                              r"\(modified later\): run nightbench pack"):
        run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "o", progress=False)
    assert not (tmp / "o").exists()
    out = CliRunner().invoke(cli, ["eval", "--dataset", str(tmp / "ds"), "--pred", str(tmp / "pred"), "--protocol",
                                   "rnw-nuscenes", "--out", str(tmp / "o2"), "--no-pack", "--quiet"])
    assert out.exit_code == 2 and "differ from the build manifest" in out.output  # read, hashed, refused
    (tmp / "ds" / pack_name("test")).write_bytes(b"not a pack")
    with pytest.raises(NightbenchError, match="gt_pack_test.npz: not a GT pack"):
        run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "o3", progress=False)


def test_cli_scores_several_protocols_and_refuses_pack_with_no_pack(packed):
    tmp, *_ = packed
    args = ["eval", "--dataset", str(tmp / "ds"), "--pred", str(tmp / "pred"), "--quiet"]
    out = CliRunner().invoke(cli, [*args, "--protocol", "rnw-nuscenes", "--protocol", "md4all-nuscenes",
                                   "--out", str(tmp / "two")])
    assert out.exit_code == 0, out.output
    assert sorted(p.name for p in (tmp / "two").iterdir()) == ["md4all-nuscenes_v2", "rnw-nuscenes_v1"]
    assert out.output.count("wrote ") == 2 and "by condition group:" in out.output
    assert "note: no GT pack for this split" in out.output  # the dataset has none yet: the way to one is named
    pack_dataset(tmp / "ds", progress=False)
    packed_run = CliRunner().invoke(cli, [*args, "--protocol", "rnw-nuscenes", "--out", str(tmp / "one")])
    assert packed_run.exit_code == 0 and "no GT pack" not in packed_run.output
    bad = CliRunner().invoke(cli, [*args, "--protocol", "rnw-nuscenes", "--pack", str(tmp), "--no-pack"])
    assert bad.exit_code == 2 and "give --pack or --no-pack, not both" in bad.output


def test_eval_imports_no_pandas_matplotlib_torch_or_devkit(packed):
    tmp, *_ = packed
    pack_dataset(tmp / "ds", progress=False)
    code = ("import sys; from nightbench.cli.main import main\n"
            "try:\n    main(['eval', '--dataset', sys.argv[1], '--pred', sys.argv[2], '--protocol', 'rnw-nuscenes',"
            " '--out', sys.argv[3], '--quiet'])\nexcept SystemExit as e:\n    assert e.code in (0, None), e.code\n"
            "print(sorted(m for m in ('pandas', 'matplotlib', 'torch', 'nuscenes', 'cv2') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code, str(tmp / "ds"), str(tmp / "pred"), str(tmp / "o")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout.strip().splitlines()[-1].replace("'", '"')) == []
