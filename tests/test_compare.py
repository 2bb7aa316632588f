"""`nightbench compare`: paired bootstrap between two results of the same protocol/dataset/split; refusals."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_nightbench, write_preds

from nightbench.errors import NightbenchError
from nightbench.metrics.compare import compare_results
from nightbench.metrics.eval_run import run_eval
from nightbench.protocols import protocol_dir


@pytest.fixture
def two(tmp_path):
    ids, gts = make_nightbench(tmp_path / "ds", n=12)
    rng = np.random.default_rng(0)
    good = [np.where(g > 0, g, 10) * rng.uniform(0.95, 1.05, g.shape) for g in gts]
    bad = [np.where(g > 0, g, 10) * rng.uniform(0.6, 1.6, g.shape) for g in gts]
    write_preds(tmp_path / "good", ids, [p.astype(np.float32) for p in good])
    write_preds(tmp_path / "bad", ids, [p.astype(np.float32) for p in bad])
    for name in ("good", "bad"):
        run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / name, out_dir=tmp_path / f"r_{name}",
                 progress=False)
    return tmp_path


def test_b_better_worse_and_same(two):
    c = compare_results(two / "r_bad" / "results.json", two / "r_good" / "results.json", n_boot=2000)
    assert c["images"] == 12
    for k in ("abs_rel", "rmse", "a1"):
        assert c["metrics"][k]["b_significantly_better"], k
    a = json.loads((two / "r_bad" / "results.json").read_text())["metrics"]
    assert c["metrics"]["abs_rel"]["a"] == pytest.approx(a["abs_rel"])
    assert c["metrics"]["abs_rel"]["improvement"] == pytest.approx(c["metrics"]["abs_rel"]["a"]
                                                                   - c["metrics"]["abs_rel"]["b"])
    rev = compare_results(two / "r_good", two / "r_bad", n_boot=2000)
    assert rev["metrics"]["abs_rel"]["b_significantly_worse"]
    assert not rev["metrics"]["abs_rel"]["b_significantly_better"]
    same = compare_results(two / "r_good", two / "r_good", n_boot=500)
    assert not any(m["b_significantly_better"] or m["b_significantly_worse"] for m in same["metrics"].values())
    # deterministic
    again = compare_results(two / "r_bad" / "results.json", two / "r_good" / "results.json", n_boot=2000)
    assert again["metrics"] == c["metrics"]


def test_refuses_different_protocols(two):
    run_eval(two / "ds", "md4all-nuscenes@1", pred=two / "good", out_dir=two / "r_md4all", progress=False)
    with pytest.raises(NightbenchError, match=r"different protocols \(protocol rnw-nuscenes@1 vs md4all-nuscenes@1"):
        compare_results(two / "r_bad", two / "r_md4all")
    # same name, edited definition: refused, naming the fields that differ
    src = yaml.safe_load((protocol_dir() / "rnw-nuscenes.yaml").read_text())
    (two / "edited.yaml").write_text(yaml.safe_dump({**src, "max_depth": 50.0}))
    run_eval(two / "ds", str(two / "edited.yaml"), pred=two / "good", out_dir=two / "r_edit", progress=False)
    with pytest.raises(NightbenchError, match=r"rnw-nuscenes@1 definitions differ in clip, depth_bins, max_depth"):
        compare_results(two / "r_bad", two / "r_edit")


def test_refuses_different_datasets_splits_and_images(two):
    # same name and ids, different GT content -> a different manifest hash
    gts = [np.load(two / "ds" / "gt" / f"f{k:03d}.npy") for k in range(12)]
    make_nightbench(two / "ds3", n=12, gts=[g * 1.5 for g in gts], name="tiny")
    run_eval(two / "ds3", "rnw-nuscenes", pred=two / "good", out_dir=two / "r_ds3", progress=False)
    with pytest.raises(NightbenchError, match=r"different datasets \(tiny .* manifest hashes differ"):
        compare_results(two / "r_bad", two / "r_ds3")
    res = json.loads((two / "r_good" / "results.json").read_text())
    (two / "r_split").mkdir()
    (two / "r_split" / "results.json").write_text(json.dumps({**res, "split": "night_test"}))
    (two / "r_split" / "per_image.csv").write_bytes((two / "r_good" / "per_image.csv").read_bytes())
    with pytest.raises(NightbenchError, match=r"different splits \(test vs night_test\)"):
        compare_results(two / "r_bad", two / "r_split")
    lines = (two / "r_good" / "per_image.csv").read_text().splitlines()
    (two / "r_split" / "results.json").write_text(json.dumps(res))
    (two / "r_split" / "per_image.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(NightbenchError, match=r"cover different images"):
        compare_results(two / "r_bad", two / "r_split")
    (two / "r_split" / "per_image.csv").unlink()
    with pytest.raises(NightbenchError, match=r"per_image.csv: per-image results file does not exist"):
        compare_results(two / "r_bad", two / "r_split")
    (two / "junk.json").write_text("{\"a\": 1}")
    with pytest.raises(NightbenchError, match="not a nightbench results file"):
        compare_results(two / "r_bad", two / "junk.json")


def test_compare_cli(two):
    r = CliRunner().invoke(cli, ["compare", str(two / "r_bad" / "results.json"), str(two / "r_good" / "results.json"),
                                 "--resamples", "1000", "--out", str(two / "cmp.json")])
    assert r.exit_code == 0, r.output
    assert "B significantly better" in r.output and "abs_rel" in r.output
    assert json.loads((two / "cmp.json").read_text())["metrics"]["abs_rel"]["b_significantly_better"]
    p = subprocess.run([sys.executable, "-m", "nightbench.cli.main",
                        "compare", str(two / "r_good"), str(two / "nowhere")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.startswith("error: ") and "Traceback" not in p.stderr
