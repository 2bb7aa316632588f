"""``nightbench synth``: click layer (CliRunner) and one real subprocess run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.synth import load_truth

REPO = Path(__file__).resolve().parents[1]


def test_cli_robotcar_writes_and_refuses_to_overwrite(tmp_path):
    runner = CliRunner()
    out = tmp_path / "rc"
    res = runner.invoke(cli, ["synth", "robotcar", "--out", str(out), "--frames", "2", "--night", "--seed", "1"])
    assert res.exit_code == 0, res.output
    seq = out / "2014-12-16-18-44-24"
    assert len(list((seq / "stereo" / "left").glob("*.png"))) == 2
    meta = json.loads((seq / "synth_world.json").read_text())
    assert meta["provenance"]["parameters"]["seed"] == 1 and meta["condition"] == "night"
    res = runner.invoke(cli, ["synth", "robotcar", "--out", str(out), "--frames", "2", "--night", "--seed", "1"])
    assert res.exit_code == 2 and "already here" in res.output and "Traceback" not in res.output
    res = runner.invoke(cli, ["synth", "robotcar", "--out", str(out), "--frames", "2", "--sequence", "yesterday"])
    assert res.exit_code == 2 and "not like 2014-12-16-18-44-24" in res.output


def test_cli_nuscenes_night_only(tmp_path):
    out = tmp_path / "ns"
    res = CliRunner().invoke(cli, ["synth", "nuscenes", "--out", str(out), "--night", "--frames", "2",
                                   "--night-scenes", "1"])
    assert res.exit_code == 0, res.output
    scenes = json.loads((out / "v1.0-mini" / "scene.json").read_text())
    assert [s["description"].split(",")[0] for s in scenes] == ["Night"]
    assert scenes[0]["nbr_samples"] == 2
    assert load_truth(out).keys() == ["scene-0001"]


def test_cli_subprocess(tmp_path):
    out = tmp_path / "rc"
    proc = subprocess.run([sys.executable, "-m", "nightbench.cli.main",
                           "synth", "robotcar", "--out", str(out), "--frames", "2"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(out)
    assert "synth robotcar:" in proc.stderr  # summary (and the progress bar) go to stderr
    assert (out / "2014-12-09-13-21-02" / "synth_world.json").is_file()
    res = CliRunner().invoke(cli, ["synth", "robotcar", "--out", str(out), "--frames", "2"])
    assert res.exit_code == 2 and res.stderr.startswith("error: ") and "Traceback" not in res.stderr
