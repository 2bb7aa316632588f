"""Every bad input to `nightbench eval` gives one line `error: <file>: <problem>`, exit code 2, no traceback, and
leaves results already in OUT untouched (each case runs with --force over an OUT holding earlier results)."""

import csv
import json
import re
import shutil

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_nightbench, make_rnw_nuscenes, sparse_gt, write_preds

from nightbench.errors import NightbenchError
from nightbench.metrics.eval_run import run_eval


@pytest.fixture
def env(tmp_path):
    ids, gts = make_nightbench(tmp_path / "ds", n=4)
    rng = np.random.default_rng(0)
    write_preds(tmp_path / "pred", ids, [rng.uniform(1, 20, (12, 16)).astype(np.float32) for _ in ids])
    run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / "pred", out_dir=tmp_path / "out", progress=False)
    return tmp_path


def base_args(t, **over):
    args = {"--dataset": t / "ds", "--pred": t / "pred", "--protocol": "rnw-nuscenes", "--out": t / "out"}
    args.update(over)
    out = []
    for k, v in args.items():
        if v is not None:
            out += [k, str(v)]
    return out + ["--quiet", "--force"]


def set_pred(t, fid, arr):
    np.save(t / "pred" / f"{fid}.npy", arr)


def _f64(value, count):
    p = np.full((12, 16), 5.0, np.float64)
    p.flat[:count] = value
    return p


def pred_with(value, count=2, shape=(12, 16)):
    p = np.full(shape, 5.0, np.float32)
    p.flat[:count] = value
    return p


def case_missing_id(t):
    (t / "pred" / "f001.npy").unlink()
    return base_args(t), r"1 of 4 split id\(s\) have no prediction file .*'f001'"


def case_extra_id(t):
    set_pred(t, "zzz", np.ones((12, 16), np.float32))
    return base_args(t), r"1 prediction file\(s\) match no id of the split: 'zzz'"


def case_two_files_one_id(t):
    np.savez(t / "pred" / "f000.npz", depth=np.ones((12, 16), np.float32))
    return base_args(t), r"two prediction files for id 'f000'"


def case_stacked_wrong_count(t):
    np.save(t / "stk.npy", np.ones((3, 12, 16), np.float32))
    return base_args(t, **{"--pred": t / "stk.npy"}), r"hold 3 maps but the split has 4 ids"


def case_stacked_wrong_shape(t):
    np.save(t / "stk.npy", np.ones((4, 12), np.float32))
    return base_args(t, **{"--pred": t / "stk.npy"}), r"must have shape \(N, H, W\)"


def case_stacked_truncated(t):
    np.save(t / "stk.npy", np.ones((4, 12, 16), np.float32))
    data = (t / "stk.npy").read_bytes()
    (t / "stk.npy").write_bytes(data[: len(data) // 2])
    return base_args(t, **{"--pred": t / "stk.npy"}), r"stk.npy: cannot read stacked predictions"


def case_aspect(t):
    set_pred(t, "f002", np.ones((12, 12), np.float32))
    return base_args(t), r"f002.npy: prediction for 'f002' is 12x12 .*more than 1 % apart"


def case_nan(t):
    set_pred(t, "f002", pred_with(np.nan, 2))
    return base_args(t), r"f002.npy: prediction for 'f002' has 2 NaN depth pixel\(s\) of 192"


def case_inf(t):
    set_pred(t, "f001", pred_with(np.inf, 3))
    return base_args(t), r"prediction for 'f001' has 3 inf"


def case_zero(t):
    set_pred(t, "f003", pred_with(0.0, 5))
    return base_args(t), r"prediction for 'f003' has 5 zero/negative"


def case_negative(t):
    set_pred(t, "f000", pred_with(-1.0, 1))
    return base_args(t), r"prediction for 'f000' has 1 zero/negative"


def case_disparity_zero(t):
    set_pred(t, "f000", pred_with(0.0, 4))
    return base_args(t) + ["--pred-type", "disparity"], r"'f000' has 4 zero/negative disparity pixel"


def case_float64_overflowing_float32(t):
    set_pred(t, "f002", _f64(1e300, 2))
    return base_args(t), r"f002.npy: prediction for 'f002' has 2 depth value\(s\) outside float32's normal range"


def case_float64_underflowing_float32(t):
    set_pred(t, "f001", _f64(1e-300, 3))
    return base_args(t), r"prediction for 'f001' has 3 depth value\(s\) outside float32's normal range"


def case_stacked_float64_overflow(t):
    stack = np.stack([_f64(5.0, 0)] * 4)
    stack[2, 0, 0] = 1e300
    np.save(t / "stk.npy", stack)
    return base_args(t, **{"--pred": t / "stk.npy"}), r"stk.npy: prediction for 'f002' has 1 depth value"


def case_int16_without_scale(t):
    set_pred(t, "f000", np.full((12, 16), 1280, np.int16))
    return base_args(t), r"prediction for 'f000' is an integer array \(int16\); give --pred-scale S"


def case_uint8_without_scale(t):
    set_pred(t, "f003", np.full((12, 16), 7, np.uint8))
    return base_args(t), r"'f003' is an integer array \(uint8\)"


def case_int64_npz_without_scale(t):
    (t / "pred" / "f001.npy").unlink()
    np.savez(t / "pred" / "f001.npz", depth=np.full((12, 16), 9, np.int64))
    return base_args(t), r"f001.npz: prediction for 'f001' is an integer array \(int64\)"


def case_pred_scale_not_positive(t):
    return base_args(t) + ["--pred-scale", "0"], r"--pred-scale must be a finite number > 0, got 0.0"


def case_truncated_pred(t):
    data = (t / "pred" / "f001.npy").read_bytes()
    (t / "pred" / "f001.npy").write_bytes(data[:100])
    return base_args(t), r"f001.npy: cannot read prediction for 'f001' \(truncated"


def case_pred_not_2d(t):
    set_pred(t, "f001", np.ones((3, 12, 16), np.float32))
    return base_args(t), r"prediction for 'f001' must be a 2-D"


def case_npz_ambiguous(t):
    (t / "pred" / "f001.npy").unlink()
    np.savez(t / "pred" / "f001.npz", a=np.ones((12, 16)), b=np.ones((12, 16)))
    return base_args(t), r"f001.npz: prediction .npz for 'f001' holds arrays"


def case_png_truncated(t):
    (t / "pred" / "f001.npy").unlink()
    ok, buf = cv2.imencode(".png", np.full((12, 16), 1000, np.uint16))
    (t / "pred" / "f001.png").write_bytes(buf.tobytes()[:40])
    return base_args(t), r"f001.png: cannot decode prediction PNG for 'f001'"


def case_png_8bit(t):
    (t / "pred" / "f001.npy").unlink()
    cv2.imwrite(str(t / "pred" / "f001.png"), np.full((12, 16), 100, np.uint8))
    return base_args(t), r"must be single-channel 16-bit"


def case_gt_truncated(t):
    p = t / "ds" / "gt" / "f002.npy"
    p.write_bytes(p.read_bytes()[:90])
    return base_args(t), r"gt/f002.npy: cannot read depth map"


def case_gt_missing(t):
    (t / "ds" / "gt" / "f002.npy").unlink()
    return base_args(t), r"gt/f002.npy: ground-truth file is missing"


def case_image_truncated(t):
    p = t / "ds" / "images" / "seq" / "f003.png"
    p.write_bytes(p.read_bytes()[:30])
    return base_args(t), r"f003.png: image file is damaged: PNG data ends early"


def case_no_valid_gt_anywhere(t):
    for p in (t / "ds" / "gt").glob("*.npy"):
        np.save(p, np.zeros((24, 32), np.float32))
    pattern = r"no image of split 'test' has a valid GT pixel under protocol rnw-nuscenes@1"
    return base_args(t) + ["--allow-modified"], pattern


def case_unknown_protocol(t):
    return base_args(t, **{"--protocol": "rnw-foo"}), r"unknown protocol 'rnw-foo' \(available: .*rnw-robotcar@1"


def case_unknown_protocol_version(t):
    return base_args(t, **{"--protocol": "rnw-nuscenes@7"}), r"unknown protocol 'rnw-nuscenes@7'"


def case_invalid_protocol_file(t):
    (t / "p.yaml").write_text("name: x\nversion: 1\nmax_dpeth: 3\n")
    return base_args(t, **{"--protocol": t / "p.yaml"}), r"p.yaml: invalid protocol: unknown field\(s\) max_dpeth"


def case_protocol_for_other_kind(t):
    pattern = r"rnw-robotcar@1 is for robotcar datasets but this dataset is nuscenes"
    return base_args(t, **{"--protocol": "rnw-robotcar"}), pattern


def case_dataset_neither_layout(t):
    (t / "junk").mkdir()
    (t / "junk" / "a.txt").write_text("x")
    return base_args(t, **{"--dataset": t / "junk"}), r"junk: not a dataset: expected nightbench's layout"


def case_dataset_missing(t):
    return base_args(t, **{"--dataset": t / "nope"}), r"nope: dataset directory does not exist"


def case_unknown_split(t):
    return base_args(t) + ["--split", "val"], r"no split 'val' \(available: test\)"


def case_pred_missing(t):
    return base_args(t, **{"--pred": t / "nothing"}), r"nothing: predictions path does not exist"


def case_pred_and_model(t):
    return base_args(t) + ["--model", "numpy:ones"], r"exactly one of --pred"


def case_neither_pred_nor_model(t):
    return base_args(t, **{"--pred": None}), r"exactly one of --pred"


CASES = [v for k, v in sorted(globals().items()) if k.startswith("case_")]


@pytest.mark.parametrize("case", CASES, ids=[c.__name__[5:] for c in CASES])
def test_bad_input(env, case):
    before = {n: (env / "out" / n).read_bytes() for n in ("results.json", "per_image.csv")}
    args, pattern = case(env)
    r = CliRunner().invoke(cli, ["eval", *args])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert re.search(pattern, lines[0]), lines[0]
    after = {n: (env / "out" / n).read_bytes() for n in ("results.json", "per_image.csv")}
    assert after == before  # nothing lost or half-written
    assert not [p for p in (env / "out").iterdir() if p.name.startswith(".")]  # no temp files left


def test_existing_results_refused_without_force(env):
    before = (env / "out" / "results.json").read_bytes()
    with pytest.raises(NightbenchError, match=r"a finished evaluation is already here \(results.json\); use --force "
                                              "to start over"):
        run_eval(env / "ds", "rnw-nuscenes", pred=env / "pred", out_dir=env / "out", progress=False)
    (env / "out" / "results.json").unlink()  # a lone per_image.csv: no record says whose it is; even --force
    for force in (False, True):  # leaves it alone
        with pytest.raises(NightbenchError, match=r"files nightbench did not write \(first: per_image.csv\)"):
            run_eval(env / "ds", "rnw-nuscenes", pred=env / "pred", out_dir=env / "out", force=force,
                     progress=False)
    (env / "out" / "results.json").write_bytes(before)


def test_gt_without_valid_pixel_is_reported_excluded_and_listed(env):
    # f001: GT only beyond the 60 m cap; f003: empty GT
    np.save(env / "ds" / "gt" / "f001.npy", np.where(sparse_gt(24, 32, 1) > 0, 75.0, 0).astype(np.float32))
    np.save(env / "ds" / "gt" / "f003.npy", np.zeros((24, 32), np.float32))
    shutil.rmtree(env / "out")
    r = CliRunner().invoke(cli, ["eval", *base_args(env), "--allow-modified"])  # GT edited after the build
    assert r.exit_code == 0, r.output
    assert "warning: 2 image(s) without a valid GT pixel were excluded from the means: f001, f003" in r.output
    res = json.loads((env / "out" / "results.json").read_text())
    assert res["counts"]["images"] == 4 and res["counts"]["images_scored"] == 2
    assert res["counts"]["images_without_valid_gt"] == 2
    assert res["images_without_valid_gt"]["ids"] == ["f001", "f003"]
    assert "excluded from every mean" in res["images_without_valid_gt"]["treatment"]
    rows = (env / "out" / "per_image.csv").read_text().splitlines()
    f001 = next(r for r in rows if r.startswith("f001,")).split(",")
    assert f001[1:10] == [""] * 9 and f001[10] == "0"   # blank metrics, 0 valid pixels
    vals = [float(r["abs_rel"]) for r in csv.DictReader(open(env / "out" / "per_image.csv")) if r["abs_rel"]]
    assert res["metrics"]["abs_rel"] == pytest.approx(np.mean(vals))


def test_gt_size_not_matching_the_protocol_crop(tmp_path):
    ids, _ = make_nightbench(tmp_path / "ds", n=2, kind="robotcar")
    write_preds(tmp_path / "p", ids, [np.ones((12, 16), np.float32)] * 2)
    with pytest.raises(NightbenchError, match=r"f000.npy: GT map is 32x24 but protocol rnw-robotcar@1 crops 1152x640"):
        run_eval(tmp_path / "ds", "rnw-robotcar", pred=tmp_path / "p", out_dir=tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("frame", ["f001", "f002"])  # with 2 workers: a pool process's chunk, this process's
def test_error_in_a_worker_process_is_reported_the_same(env, frame):
    set_pred(env, frame, pred_with(np.nan, 2))
    with pytest.raises(NightbenchError, match=rf"prediction for '{frame}' has 2 NaN"):
        run_eval(env / "ds", "rnw-nuscenes", pred=env / "pred", out_dir=env / "o2", workers=2, progress=False)
    assert not (env / "o2").exists()


def test_an_error_waits_for_the_image_decodes_running_beside_it(tmp_path, monkeypatch):
    """A dataset without stored luminance has its test images decoded on a thread while the frames are scored; the
    decoder captures file descriptor 2 while it runs, so an error found meanwhile is raised only once the decodes
    have ended (else its message went into the capture and the interpreter could exit inside the decoder)."""
    import threading
    import time

    from nightbench.metrics import evaluate

    ids, _ = make_rnw_nuscenes(tmp_path / "rnw", n=3, h=96, w=192)
    write_preds(tmp_path / "pred", ids, [np.full((48, 96), 10.0, np.float32), pred_with(np.nan, 1, (48, 96)),
                                         np.full((48, 96), 10.0, np.float32)])
    decoding, real = threading.Event(), evaluate.decode_grey
    ended: list[str] = []

    def slow_decode(path, *args):
        decoding.set()
        time.sleep(0.2)
        ended.append(str(path))
        return real(path, *args)

    monkeypatch.setattr(evaluate, "decode_grey", slow_decode)
    with pytest.raises(NightbenchError, match=r"prediction for '.*00001' has 1 NaN"):
        run_eval(tmp_path / "rnw", "rnw-nuscenes", pred=tmp_path / "pred", split="night_test",
                 out_dir=tmp_path / "o", progress=False)
    assert decoding.is_set() and len(ended) == 3  # every decode of the chunk ended before the error left eval
