"""`nightbench build robotcar` on the synthetic world (day and night), checked against its analytic truth.

Uses the shared session fixture (tests/synth_fixtures.py: a few dozen frames per sequence, a stop in the middle,
+-6.5 s of LiDAR/INS around the images). GT uses the default +-4 s window.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.synth import synth_robotcar_root  # noqa: F401  (session fixture)
from support.truthcheck import check_frame, summarize

from nightbench.builders.robotcar import PRESETS, BuildOptions, build_robotcar
from nightbench.builders.robotcar.gt import GtParams
from nightbench.builders.robotcar.selection import SelectionParams
from nightbench.builders.robotcar.sequence import load_sequence
from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.synth import load_truth

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]
SHARED_SPLITS = REPO.parent / "shared" / "reference" / "rnw_splits" / "robotcar"
# The small shared fixture crawls (under 1 m/s) around its stop, so the static threshold is lowered to 0.02 m/s
# (a stationary frame moves 0.01 m/s at most: the interval from the previous, still rolling frame) and test frames
# are not spaced apart.
SEL = SelectionParams(min_speed=0.02, test_fraction=0.3, gap_s=0.05, spacing=0.0, min_gt_points=1000)


def build(root, out, preset, selection=SEL, **kw):
    return build_robotcar(BuildOptions(raw=root, calib=root, out=out, preset=preset, selection=selection, **kw))


@pytest.fixture(scope="module")
def built(synth_robotcar_root, tmp_path_factory):  # noqa: F811
    base = tmp_path_factory.mktemp("rc_synth")
    return {p: (build(synth_robotcar_root, base / p, p), base / p) for p in ("rc-night", "rc-day")}


@pytest.mark.parametrize("preset", ["rc-night", "rc-day"])
def test_gt_matches_analytic_depth_and_occlusion_removed(synth_robotcar_root, built, preset):  # noqa: F811
    res, out = built[preset]
    seq_name = PRESETS[preset]["sequence"]
    truth = load_truth(synth_robotcar_root)
    ds = open_dataset(out)
    test = ds.split_ids("test")
    assert len(test) >= 2
    seq = load_sequence(synth_robotcar_root, synth_robotcar_root, seq_name)
    checks = [check_frame(seq, truth, int(fid), GtParams()) for fid in test]
    s = summarize(checks)
    # Every kept pixel against the analytic depth: along its point's own ray the GT is exact (float32), and at
    # the pixel centre it is within the sub-pixel rounding of the projection (about 0.1 % median on the road).
    assert s["median_rel_err_ray"] < 1e-5 and s["p95_rel_err_ray"] < 1e-4
    assert s["median_rel_err_centre"] < 1.5e-3
    # The stored GT is exactly the checked GT.
    for fid, c in zip(test, checks):
        assert ds.load_gt(fid).astype(bool).sum() == c["kept_pixels"]
    # Occlusion: a few % of the accumulated points are hidden; most are removed, nearly all visible ones kept.
    assert 0.005 < s["share_occluded"] < 0.15
    assert s["occluded_removed_share"] > 0.5 and s["visible_kept_share"] > 0.99


@pytest.mark.parametrize("preset", ["rc-night", "rc-day"])
def test_static_frames_dropped_and_segments_cut(synth_robotcar_root, preset, tmp_path):  # noqa: F811
    seq_name = PRESETS[preset]["sequence"]
    seq = load_sequence(synth_robotcar_root, synth_robotcar_root, seq_name)
    split = tmp_path / "test_split.txt"
    split.write_text(f"{seq.stereo_t[0]}\n")  # the first frame tests; every other moving frame may train
    # Stationary frames move at most 0.01 m/s here (from the previous, still rolling frame): threshold 0.01 m/s.
    res = build(synth_robotcar_root, tmp_path / "ds", preset, test_split=split,
                selection=replace(SEL, min_speed=0.01, gap_s=0.0))
    truth = load_truth(synth_robotcar_root)
    ds = open_dataset(tmp_path / "ds")
    train = ds.frames("train")
    t = np.array([f.timestamp for f in train])
    assert not truth.stationary(seq_name, t).any()
    stopped = seq.stereo_t[truth.stationary(seq_name, seq.stereo_t)]
    assert len(stopped) >= 2 and res.record["static_frames_removed"] >= len(stopped)
    segs = ds.train_segments()
    assert len(segs) == 2  # cut where the vehicle stops
    assert segs[0][-1].timestamp < stopped[0] < stopped[-1] < segs[1][0].timestamp
    for s in segs:
        idx = np.searchsorted(seq.stereo_t, [f.timestamp for f in s])
        assert len(s) >= 3 and np.all(np.diff(idx) == 1)  # consecutive frames only: triplets never cross a cut


def test_rnw_layout_scored_by_eval(synth_robotcar_root, tmp_path):  # noqa: F811
    build(synth_robotcar_root, tmp_path / "rnw", "rc-night", layout="rnw")
    root = tmp_path / "rnw" / PRESETS["rc-night"]["sequence"]
    ds = open_dataset(root)
    assert ds.layout == "rnw-robotcar"
    truth = load_truth(synth_robotcar_root)
    pred = tmp_path / "pred"
    pred.mkdir()
    for fid in ds.split_ids("test"):
        d = truth.camera_depth(PRESETS["rc-night"]["sequence"], int(fid))
        d = d[160:800, 64:1216]  # the protocol's 1152x640 centre crop, as a network on the cropped image sees it
        np.save(pred / f"{fid}.npy", np.where(np.isfinite(d), d, 200.0).astype(np.float32))
    r = CliRunner().invoke(cli, ["eval", "--dataset", str(root), "--pred", str(pred), "--protocol", "rnw-robotcar",
                                 "--out", str(tmp_path / "res"), "--quiet"])
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "res" / "results.json").read_text())
    assert res["counts"]["images"] == len(ds.split_ids("test"))
    # Perfect predictions score near-perfectly; what remains is GT that the occlusion filter kept (~2 % of pixels).
    assert res["metrics"]["abs_rel"] < 0.05 and res["metrics"]["a1"] > 0.95
    assert res["dataset"]["layout"] == "rnw-robotcar"


def test_split_file_for_the_synthetic_sequence_and_published_mismatch(synth_robotcar_root, built,  # noqa: F811
                                                                      tmp_path):
    res, out = built["rc-night"]
    ds = open_dataset(out)
    seq_name = PRESETS["rc-night"]["sequence"]
    split = tmp_path / "test_split.txt"
    split.write_text("".join(f"{i}\n" for i in ds.split_ids("test")[::-1]))  # RNW's format, any order
    res2 = build(synth_robotcar_root, tmp_path / "from_split", "rc-night", test_split=split, layout="rnw")
    assert res2.test_frames == res.test_frames
    ds2 = open_dataset(tmp_path / "from_split" / seq_name)
    # the file's order is kept: RNW's eval pairs line i of test_split.txt with row i of predictions.npy
    assert ds2.split_ids("test") == ds.split_ids("test")[::-1]
    assert (tmp_path / "from_split" / seq_name / "test_split.txt").read_text() == split.read_text()
    assert ds2.meta["test_order"] == "test split file" and ds.meta["test_order"] == "time"
    # read as RNW's released code reads it
    from support import rnw_loaders as rnw

    root = str(tmp_path / "from_split" / seq_name)
    chunks, K = rnw.robotcar_train_items(root)
    assert [len(c) for c in chunks] == [len(seg) for seg in ds2.train_segments()]
    assert {rnw.robotcar_read(item).shape for c in chunks for item in c} == {(960, 1280, 3)}  # >= the 1152x640 crop
    np.testing.assert_allclose(K[:3, :3], ds.frame(ds.split_ids("test")[0]).K, rtol=1e-6)
    items = rnw.robotcar_test_items(root)
    assert items == ds.split_ids("test")[::-1]  # prediction row i <-> line i, the order the user gave
    for item in items:
        assert rnw.robotcar_read(f"{root}/rgb/{item}").shape == (960, 1280, 3)
        assert np.load(f"{root}/depth/{item}_depth.npy").shape == (960, 1280)
    published = SHARED_SPLITS / seq_name / "test_split.txt"
    if not published.is_file():
        pytest.skip(f"published RNW split files not available at {published}")
    with pytest.raises(NightbenchError, match="411 of 411 timestamps are not images of sequence 2014-12-16"):
        build(synth_robotcar_root, tmp_path / "published", "rc-night", test_split=published)
