"""``nightbench demo --quick`` end to end as a real subprocess: every artefact it names exists and is valid."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_run(module_dir):
    out = module_dir / "run"
    proc = subprocess.run([sys.executable, "-m", "cli.main", "demo", "--quick", "--no-progress", "--out", str(out)],
                          capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout, json.loads((out / "demo_summary.json").read_text())


def test_every_named_artefact_exists(demo_run):
    out, stdout, summary = demo_run
    assert set(summary["datasets"]) == {"rc-day", "rc-night", "ns-day", "ns-night"}
    for name, path in summary["datasets"].items():
        meta = json.loads((out / "datasets" / name / "dataset.json").read_text())
        assert path == str(out / "datasets" / name) and meta["name"] == name
        assert meta["splits"]["test"] >= 1 and meta["splits"]["train"] >= 3
    import torch

    for key, path in summary["models"].items():
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        mode = "rnw" if key.endswith("-rnw") else "day"  # rc-day and the untrained rc-untrained are day models
        assert ckpt["format"] == "nightbench-checkpoint" and ckpt["mode"] == mode
        assert (ckpt["step"] == 0) == key.endswith("-untrained")
        assert set(ckpt["models"]) == ({"depth", "pose", "disc"} if mode == "rnw" else {"depth", "pose"})
    for key, path in summary["results"].items():
        res = json.loads(open(path).read())
        assert res["dataset"]["name"] == key.split("/")[0]
        assert res["protocol"]["name"].split("@")[0] in ("rnw-robotcar", "rnw-nuscenes")
        assert 0 < res["metrics"]["abs_rel"] < 10 and res["counts"]["images"] >= 1
    for key, path in summary["reports"].items():
        html = open(path).read()
        assert "<table" in html and "data:image/png;base64" in html and key.split("/")[0] in html
    board = open(summary["leaderboard"]["csv"]).read()
    assert board.count("nightbench demo") == 8  # RNW, the day model and the two references on both benchmarks
    assert "2 training steps per model at batch 1 is a check that every stage connects, not enough to learn" in stdout
    for line, dataset in zip(summary["comparison"], ("rc-night", "ns-night")):
        assert line in stdout and line.startswith(f"{dataset} AbsRel")
        bench = dataset[:2]
        for key in ("rnw", "day", "constant", "untrained"):
            res = json.loads(open(summary["results"][f"{dataset}/{bench}-{key}"]).read())
            assert f"{res['metrics']['abs_rel']:.4f}" in line
    for ds in ("rc-night", "ns-night"):
        md = open(summary["leaderboard"][ds]).read()
        assert "published" in md and "RNW (nightbench demo)" in md
    for path in [*summary["datasets"].values(), *summary["models"].values(), *summary["results"].values(),
                 *summary["reports"].values()]:
        assert path in stdout  # the demo prints where everything is


def test_rerun_reuses_everything(demo_run):
    out, _, summary = demo_run
    stamps = {p: (out / p).stat().st_mtime_ns for p in ("datasets/rc-night/dataset.json", "runs/rc-rnw/best.pt",
                                                          "results/ns-night/ns-rnw/results.json")}
    proc = subprocess.run([sys.executable, "-m", "cli.main", "demo", "--quick", "--no-progress", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert {p: (out / p).stat().st_mtime_ns for p in stamps} == stamps
    again = json.loads((out / "demo_summary.json").read_text())
    assert again["results"] == summary["results"]


def test_comparison_verdict_needs_a_trained_model_better_than_both_references():
    from nightbench.demo import comparison_verdict

    refs = {"constant": 0.40, "untrained": 0.55}
    assert comparison_verdict({"rnw": 0.30, "day": 0.60, **refs}).startswith("learned")
    assert comparison_verdict({"rnw": 0.45, "day": 0.39, **refs}).startswith("learned")
    assert comparison_verdict({"rnw": 0.41, "day": 0.40, **refs}).startswith("no learning")
    assert comparison_verdict({"rnw": 0.50, "day": 0.45, "constant": 0.60, "untrained": 0.44}).startswith("no learn")

