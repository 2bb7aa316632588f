"""Done-when: a short CPU run of `nightbench train day` on the synthetic world lowers the test AbsRel
(median-scaled) clearly below the untrained network's and a constant-depth predictor's.

The synthetic world end to end: `nightbench synth robotcar` -> `nightbench build robotcar` (rc-day) ->
`nightbench train day`, scored against the world's analytic depth of the test frames (an independent truth:
neither the LiDAR GT nor nightbench's metrics engine); plus the user path `nightbench eval --model ...
--resize-to 1152x640 --protocol rnw-robotcar` on the learned checkpoint, scored better than a constant depth.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.datasets.dataset import open_dataset
from nightbench.geometry.crops import Crop
from nightbench.models.inference import predictor_from_checkpoint

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("one_torch_thread")]


def median_scaled_abs_rel(pred: np.ndarray, gt: np.ndarray) -> float:
    """mean |s*pred - gt| / gt over finite gt in (0, 40) m, s = median(gt) / median(pred) (Zhou et al.)."""
    m = np.isfinite(gt) & (gt > 0) & (gt < 40)
    p = pred[m] * np.median(gt[m]) / np.median(pred[m])
    return float(np.mean(np.abs(p - gt[m]) / gt[m]))


def _train(args: list[str]) -> None:
    res = CliRunner().invoke(cli, ["train", "day", *args, "--no-progress"])
    assert res.exit_code == 0, res.output


SYN_W, SYN_H = 288, 160  # the truth-warp check runs at the 1.8 aspect of the 1152x640 crop


def _invoke(args: list[str]) -> None:
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, f"{' '.join(args)}\n{res.output}"


def _results(tmp_path, ds_dir, name: str, *source: str) -> dict:
    out = tmp_path / "results" / name
    _invoke(["eval", "--dataset", str(ds_dir), *source, "--protocol", "rnw-robotcar", "--out", str(out), "--quiet"])
    return json.loads((out / "results.json").read_text())


def _truth_warp_errors(raw, ds, flip: bool, rule: str = "pixel-centre") -> tuple[float, float, float]:
    """Reconstruct the target of a training triplet from its next frame through the synthetic world's exact depth
    and poses, using the training pipeline's images and intrinsics (crop, resize, optional flip; principal point by
    the recipe's ``intrinsics`` rule). Returns the mean absolute error of the reconstruction, of the unwarped next
    frame and of a warp with the inverse motion, over pixels with a surface."""
    import cv2
    import torch.nn.functional as nnf

    from nightbench.geometry.transforms import inv_se3
    from nightbench.models.warping import source_coordinates
    from nightbench.synth import load_truth
    from nightbench.train.data import TripletDataset, flip_intrinsics

    truth = load_truth(raw)
    data = TripletDataset(ds, "train", SYN_W, SYN_H, flip=False, intrinsics=rule)
    prev, cur, nxt = data.items[len(data) // 2]
    item = data[len(data) // 2]
    key = cur.sequence
    T_vc = truth.T_vehicle_camera(key)
    T_world_cam = truth.T_world_vehicle(key, [cur.timestamp, nxt.timestamp]) @ T_vc
    T_next_cur = inv_se3(T_world_cam[1]) @ T_world_cam[0]
    depth = data.crop.apply(truth.camera_depth(key, cur.timestamp))
    depth = cv2.resize(depth.astype(np.float32), (SYN_W, SYN_H), interpolation=cv2.INTER_NEAREST)
    valid = np.isfinite(depth)
    depth[~valid] = 1e3
    images, K = item["images"], item["K"].numpy().astype(np.float64)
    if flip:  # mirror everything: images, intrinsics, depth, and the motion conjugated by diag(-1, 1, 1)
        images, K = images.flip(-1), flip_intrinsics(K, SYN_W, rule)
        depth, valid = depth[:, ::-1].copy(), valid[:, ::-1].copy()
        F = np.diag([-1.0, 1, 1, 1])
        T_next_cur = F @ T_next_cur @ F
    inner = valid.copy()
    inner[:8], inner[-8:], inner[:, :8], inner[:, -8:] = False, False, False, False

    def error(T: np.ndarray) -> float:
        """Samples at exactly the projected positions (align_corners=True with a (W - 1) normalisation): this checks
        the data, not the training warp, whose released convention stretches by W / (W - 1)."""
        xy = source_coordinates(torch.from_numpy(depth)[None, None], torch.from_numpy(T).float()[None],
                                torch.from_numpy(K).float()[None])
        grid = torch.stack([xy[..., 0] / (SYN_W - 1), xy[..., 1] / (SYN_H - 1)], -1) * 2 - 1
        out = nnf.grid_sample(images[2][None], grid, align_corners=True)[0]
        return float((out - images[1]).abs().mean(0).numpy()[inner].mean())

    return error(T_next_cur), error(np.eye(4)), error(inv_se3(T_next_cur))


@pytest.fixture(scope="module")
def synthetic_day(tmp_path_factory):
    """(raw log folder, built rc-day dataset): a 4 s synthetic drive in RobotCar's formats, built at 1280x960
    with the 1152x640 training crop; the last 30 % holds the test frames, GT from +-4 s of LMS scans."""
    pytest.importorskip("nightbench.synth")
    pytest.importorskip("nightbench.builders.robotcar")
    root = tmp_path_factory.mktemp("synthetic_world")
    raw, day = root / "raw", root / "rc-day"
    _invoke(["synth", "robotcar", "--out", str(raw), "--frames", "64"])
    _invoke(["build", "robotcar", "--raw", str(raw), "--calib", str(raw), "--preset", "rc-day", "--out", str(day),
             "--window", "4", "--test-gap", "0.3", "--test-fraction", "0.3", "--test-spacing", "1",
             "--min-gt-points", "100"])
    return raw, day


def test_training_inputs_agree_with_the_analytic_world(synthetic_day):
    """The training pipeline's images and intrinsics (crop, resize, flip) reconstruct a frame from its neighbour
    through the world's exact depth and motion, better than no warp and than the inverse motion: exactly alike
    with and without flipping under the pixel-centre rule; the released rule (principal point c s on resize,
    W - c on flip: 0.375 px and 0.625 px off at this 1/4 scale) still reconstructs, a little worse."""
    raw, day = synthetic_day
    ds = open_dataset(day)
    assert ds.train_crop == Crop(64, 160, 1152, 640)
    assert len(ds.train_segments("train")[0]) >= 10 and ds.split_ids("test")
    errors = [_truth_warp_errors(raw, ds, flip) for flip in (False, True)]
    released = [_truth_warp_errors(raw, ds, flip, "release") for flip in (False, True)]
    for err, err_identity, err_inverse in errors + released:
        assert err < 0.7 * err_identity and err < 0.5 * err_inverse, (errors, released)
    assert errors[0][0] == pytest.approx(errors[1][0], rel=1e-3)  # flipping changes nothing
    assert released[0][0] > errors[0][0] and released[1][0] > errors[1][0], (errors, released)
    print("truth warp errors (pixel-centre, release):", errors, released)


# Learning on CPU within a CI budget: 128x64 (a 1152x640 crop squeezed to aspect 2), ResNet-18, batch 2, a constant
# learning rate of 3e-4 (the recipe's 1e-4 needs many more steps). Measured (benchmarks/train_synthetic.py, seeds
# 0, 1, LiDAR GT): AbsRel 0.344 and 0.338 after 150 steps against 0.555 untrained and 0.555 for a constant depth
# (batch 4 costs 1.5x the time for 0.30 and 0.32; 100 steps at batch 4 reach only 0.40 and 0.44; lr 6e-4 diverges).
LEARN_W, LEARN_H, LEARN_STEPS = 128, 64, 150
LEARN = ["--set", f"width={LEARN_W}", "--set", f"height={LEARN_H}", "--set", "batch_size=2",
         "--set", "encoder_layers=18", "--set", "num_workers=0", "--set", "checkpoint_every=0",
         "--set", "preview_every=0", "--set", "epoch_checkpoint_every=0", "--set", "log_every=10",
         "--set", "warmup_iters=0", "--set", "lr=3e-4", "--set", "epochs=1000", "--pretrained", "none"]


@pytest.fixture(scope="module")
def learned(synthetic_day, module_dir):
    """The untrained network (0 iterations) and a LEARN_STEPS run, both at LEARN_W x LEARN_H."""
    _, day = synthetic_day
    runs = {"untrained": module_dir / "untrained", "run": module_dir / "run"}
    for name, steps in (("untrained", 0), ("run", LEARN_STEPS)):
        _train(["--dataset", str(day), "--out", str(runs[name]), *LEARN, "--set", f"max_steps={steps}"])
    return runs


def test_train_day_learns_the_synthetic_world(synthetic_day, learned):
    raw, day = synthetic_day
    from nightbench.synth import load_truth

    ds = open_dataset(day)
    truth = load_truth(raw)
    frames = ds.frames("test")
    gts = []
    for f in frames:  # analytic depth of each test frame over the training crop, at the network's resolution
        depth = ds.train_crop.apply(truth.camera_depth(f.sequence, f.timestamp))
        gts.append(cv2.resize(depth.astype(np.float32), (LEARN_W, LEARN_H), interpolation=cv2.INTER_NEAREST))
    score = {}
    for name in ("run", "untrained"):
        predict = predictor_from_checkpoint(learned[name] / "best.pt")
        score[name] = np.mean([median_scaled_abs_rel(predict(ds.load_image(f.id)), g) for f, g in zip(frames, gts)])
    score["constant"] = np.mean([median_scaled_abs_rel(np.ones_like(g), g) for g in gts])
    print(f"synthetic world AbsRel over {len(frames)} test frames:", score)
    assert score["run"] < 0.75 * score["constant"], score
    assert score["run"] < 0.75 * score["untrained"], score


def test_synthetic_world_pipeline(synthetic_day, learned, tmp_path):
    """The user path on the learned checkpoint: nightbench eval --model under rnw-robotcar (its LiDAR GT, its
    1.8-aspect check: the 128x64 output is resized to the 1152x640 GT crop with --resize-to, nearest neighbour as
    the protocol resizes), next to a constant prediction scored through --pred; the trained model scores better."""
    _, day = synthetic_day
    ds = open_dataset(day)
    const_dir = tmp_path / "const"
    const_dir.mkdir()
    for i in ds.split_ids("test"):
        np.save(const_dir / f"{i}.npy", np.full((640, 1152), 10.0, np.float32))
    trained = _results(tmp_path, day, "trained", "--model", str(learned["run"] / "best.pt"), "--resize-to", "1152x640")
    const = _results(tmp_path, day, "constant", "--pred", str(const_dir))
    n = len(ds.split_ids("test"))
    for res in (trained, const):
        assert res["counts"]["images"] == n and np.isfinite(res["metrics"]["abs_rel"])
    print("synthetic world AbsRel under rnw-robotcar (trained / constant):", trained["metrics"]["abs_rel"],
          const["metrics"]["abs_rel"])
    assert trained["metrics"]["abs_rel"] < 0.9 * const["metrics"]["abs_rel"], (trained["metrics"], const["metrics"])
