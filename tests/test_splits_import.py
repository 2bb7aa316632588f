"""RNW split files: parsing, conversion to nightbench's format, and the `nightbench splits import-rnw` command."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.datasets.splits import format_rnw_train_split, import_rnw, read_robotcar_split
from nightbench.errors import NightbenchError

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "reference" / "rnw_splits"


def test_robotcar_train_format_runs_and_chunks(tmp_path):
    f = tmp_path / "train_split.txt"
    f.write_text("# header\n100 1\n200 1\n------\n300 2\n\n400 2\n")
    s = read_robotcar_split(f)
    assert s.timestamps == [100, 200, 300, 400] and s.chunks == [1, 1, 2, 2] and s.runs == [0, 0, 1, 1]
    again = tmp_path / "again.txt"
    again.write_text(format_rnw_train_split("seq", [[(100, 1), (200, 1)], [(300, 2), (400, 2)]]))
    s2 = read_robotcar_split(again)
    assert (s2.timestamps, s2.chunks, s2.runs) == (s.timestamps, s.chunks, s.runs)


def test_split_errors(tmp_path):
    f = tmp_path / "test_split.txt"
    f.write_text("100\nabc\n")
    with pytest.raises(NightbenchError, match="line 2") as e:
        read_robotcar_split(f)
    assert "test_split.txt" in str(e.value)
    f.write_text("100\n100\n")
    with pytest.raises(NightbenchError, match="listed twice"):
        read_robotcar_split(f)
    f.write_text("# only a comment\n")
    with pytest.raises(NightbenchError, match="no timestamps"):
        read_robotcar_split(f)
    with pytest.raises(NightbenchError, match="does not exist"):
        read_robotcar_split(tmp_path / "nope.txt")
    with pytest.raises(NightbenchError, match="no RNW split files"):
        import_rnw(tmp_path, tmp_path / "out")


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"published RNW split files not available at {SHARED}")
def test_import_published_rnw_splits(tmp_path):
    r = CliRunner().invoke(cli, ["splits", "import-rnw", str(SHARED), "--out", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    meta = json.loads((tmp_path / "s" / "splits.json").read_text())
    c = meta["counts"]
    assert c["robotcar/2014-12-16-18-44-24/test"] == 411 and c["robotcar/2014-12-09-13-21-02/test"] == 159
    assert c["nuscenes/night_test"] == 500 and c["nuscenes/day_test"] == 500
    night_train = (SHARED / "robotcar/2014-12-16-18-44-24/train_split.txt").read_text().splitlines()
    n_frames = sum(1 for ln in night_train if ln.strip() and not ln.startswith("#") and set(ln.strip()) != {"-"})
    n_dash = sum(1 for ln in night_train if ln.strip() and set(ln.strip()) == {"-"})
    assert c["robotcar/2014-12-16-18-44-24/train"] == n_frames
    seg = (tmp_path / "s/robotcar/2014-12-16-18-44-24/train_segments.csv").read_text().splitlines()
    assert seg[0] == "id,segment,chunk" and int(seg[-1].split(",")[1]) == n_dash
    test_ids = (tmp_path / "s/robotcar/2014-12-16-18-44-24/test.txt").read_text().split()
    assert test_ids[0] == (SHARED / "robotcar/2014-12-16-18-44-24/test_split.txt").read_text().split()[0]
    assert len(meta["sources"]) == 8 and all(len(h) == 64 for h in meta["sources"].values())
    assert (tmp_path / "s/nuscenes/night_train_scenes.txt").read_text().count("\n") == 44
    # The converted test file is itself a valid split file for the builder.
    assert len(read_robotcar_split(tmp_path / "s/robotcar/2014-12-16-18-44-24/test.txt").timestamps) == 411
    # No overwrite without --force; a real subprocess reports it in one line.
    p = subprocess.run([sys.executable, "-m", "nightbench.cli.main", "splits", "import-rnw", str(SHARED), "--out",
                        str(tmp_path / "s")], cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 2 and "use --force" in p.stderr and "Traceback" not in p.stderr
    r = CliRunner().invoke(cli, ["splits", "import-rnw", str(SHARED), "--out", str(tmp_path / "s"), "--force"])
    assert r.exit_code == 0
