"""``nightbench demo --quick`` end to end as a real subprocess: every artefact it names exists and is valid."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_run(module_dir):
    out = module_dir / "run"
    proc = subprocess.run([sys.executable, "-m", "nightbench.cli.main",
                           "demo", "--quick", "--no-progress", "--out", str(out)],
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
    assert ("2 iterations per day model and 2 per RNW model at batch 1, 128x64, from scratch is a check that every "
            "stage connects, not enough to learn depth") in stdout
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
    """A re-run (in-process: the subprocess above is the command's one) writes nothing but its summary; a deleted
    report is rendered again, and only that one."""
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    out, _, summary = demo_run
    kept = ["datasets/rc-night/dataset.json", "runs/rc-rnw/best.pt", "results/ns-night/ns-rnw/results.json",
            "leaderboard.csv", *(str(Path(p).relative_to(out)) for p in summary["reports"].values())]
    gone = Path(summary["reports"]["rc-night/rc-day"])
    gone.unlink()
    kept.remove(str(gone.relative_to(out)))
    stamps = {p: (out / p).stat().st_mtime_ns for p in kept}
    res = CliRunner().invoke(cli, ["demo", "--quick", "--no-progress", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert {p: (out / p).stat().st_mtime_ns for p in kept} == stamps
    assert gone.is_file()
    again = json.loads((out / "demo_summary.json").read_text())
    assert again["results"] == summary["results"] and again["reports"] == summary["reports"]


def test_comparison_verdict_needs_a_trained_model_clearly_better_than_both_references():
    from nightbench.demo import comparison_verdict

    refs = {"constant": 0.40, "untrained": 0.55}
    both = {"constant": True, "untrained": True}
    assert comparison_verdict({"rnw": 0.30, "day": 0.60, **refs}, both).startswith("learned: RNW")
    assert comparison_verdict({"rnw": 0.45, "day": 0.36, **refs}, both).startswith("learned: the day model")
    # below both references, but by less than 10 %, or not significantly: no clear learning
    assert comparison_verdict({"rnw": 0.45, "day": 0.39, **refs}, both).startswith("no clear learning: the day model "
                                                                                   "is below both references by 2.5 %")
    assert comparison_verdict({"rnw": 0.30, "day": 0.60, **refs}, {"constant": False, "untrained": True}
                              ).startswith("no clear learning")
    assert comparison_verdict({"rnw": 0.41, "day": 0.40, **refs}, both).startswith("no learning shown")
    assert comparison_verdict({"rnw": 0.50, "day": 0.45, "constant": 0.60, "untrained": 0.44}, both
                              ).startswith("no learning shown")


def test_demo_scoring_of_a_prepared_output_says_whether_it_learned(tmp_path):
    """The demo's comparison on a prepared tiny output scored by ``nightbench eval``: a trained row close to the GT
    learned; rows whose errors are a little below the references' on every image, or far below on average but
    only on some images, did not learn clearly."""
    from support.eval_data import make_nightbench, write_preds

    from nightbench.demo import _comparison_line, _significance
    from nightbench.metrics.eval_run import run_eval

    ids, gts = make_nightbench(tmp_path / "ds", n=12)
    rng = np.random.default_rng(0)
    noise = [rng.uniform(0.5, 1.5, g.shape) for g in gts]

    def score(key, error_scale):  # prediction = GT with the shared noise scaled per image (0: exact)
        preds = [(np.where(g > 0, g, 10) * (1 + k * (n - 1))).astype(np.float32)
                 for g, n, k in zip(gts, noise, error_scale)]
        write_preds(tmp_path / key, ids, preds)
        res = run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / key, out_dir=tmp_path / f"r_{key}",
                       force=True, progress=False)
        return str(tmp_path / f"r_{key}" / "results.json"), res.metrics["abs_rel"]

    def verdict(rows):
        results, abs_rel = {}, {}
        for key, scale in rows.items():
            results[f"ns-night/ns-{key}"], abs_rel[key] = score(key, scale)
        return _comparison_line("ns-night", abs_rel, _significance(results, "ns-night", "ns", abs_rel))

    refs = {"constant": [1.0] * 12, "untrained": [1.05] * 12}
    assert "-> learned: the day model beats both references clearly" in verdict(
        {**refs, "day": [0.3] * 12, "rnw": [0.9] * 12})
    assert "-> no clear learning: RNW is below both references" in verdict(
        {**refs, "day": [1.2] * 12, "rnw": [0.97] * 12})
    # a large mean gain from two images only: not significant over 12 images
    assert "-> no clear learning: the day model" in verdict(
        {**refs, "day": [0.0, 0.0] + [1.0] * 10, "rnw": [1.2] * 12})


def test_a_built_wheel_installed_in_a_fresh_venv_runs_eval_on_the_demo_output(demo_run, tmp_path):
    """Issue 25: ``pip wheel`` of the project, installed (without dependencies: they come from this environment,
    added as a plain path) into a fresh venv, holds only the ``nightbench`` import package and scores the demo's
    NS-Night constant-depth predictions to the demo's own numbers, from outside the source tree."""
    import os
    import sysconfig
    import zipfile

    out, _, summary = demo_run
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(tmp_path / "dist"), str(Path(__file__).resolve().parents[1])], check=True,
                   capture_output=True, timeout=300)
    [wheel] = (tmp_path / "dist").glob("nightbench-*.whl")
    assert {n.split("/")[0] for n in zipfile.ZipFile(wheel).namelist()} == {"nightbench",
                                                                            wheel.name.split("-py3")[0] + ".dist-info"}
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")  # a path only: no .pth of it runs
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
                   check=True, capture_output=True, timeout=300)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = subprocess.run([str(py), "-c", "import nightbench; print(nightbench.__file__)"], cwd=tmp_path,
                           capture_output=True, text=True, env=env, check=True).stdout.strip()
    assert where.startswith(str(site))
    res_dir = tmp_path / "res"
    p = subprocess.run([str(venv / "bin" / "nightbench"), "eval", "--dataset", summary["datasets"]["ns-night"],
                        "--pred", str(out / "predictions" / "ns-night" / "constant"), "--protocol", "rnw-nuscenes",
                        "--out", str(res_dir), "--quiet"], cwd=tmp_path, capture_output=True, text=True, env=env,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    ours = json.loads((res_dir / "results.json").read_text())["metrics"]
    assert ours == json.loads(open(summary["results"]["ns-night/ns-constant"]).read())["metrics"]
