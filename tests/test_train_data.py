"""Training data: triplets inside runs, crop/resize/flip intrinsics, deterministic batches, recipes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nightbench.datasets.dataset import open_dataset
from nightbench.datasets.writer import DatasetWriter
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.train.data import (
    FrameDataset,
    TripletDataset,
    draw,
    epoch_batches,
    flip_intrinsics,
    prepare_image,
    reference_batch,
    train_split_name,
    training_crop,
    triplets,
)
from nightbench.train.recipes import ABLATIONS, apply_overrides, load_recipe, resolve


def _two_run_dataset(root, crop=None, size=(96, 64)):
    """Two runs (segments 0 and 1) of 4 and 3 frames with random images."""
    w, h = size
    wr = DatasetWriter(root)
    rng = np.random.default_rng(0)
    frames, ids = [], []
    for k, seg in enumerate([0, 0, 0, 0, 1, 1, 1]):
        fid = str(1000 + k)
        wr.write_image(f"images/s/{fid}.png", rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
        frames.append({"id": fid, "sequence": "s", "timestamp": 1000 + k, "image": f"images/s/{fid}.png",
                       "width": w, "height": h, "fx": 50.0, "fy": 50.0, "cx": 47.5, "cy": 31.5,
                       "segment": seg, "split": "train", "gt": ""})
        ids.append(fid)
    wr.finish_nightbench(name="t", kind="robotcar", tool="test", parameters={}, frames=frames, splits={"train": ids},
                         extra={"train_crop": crop})
    return open_dataset(root)


def test_triplets_never_cross_runs(tmp_path):
    ds = _two_run_dataset(tmp_path)
    trip = triplets(ds)
    assert [(a.id, b.id, c.id) for a, b, c in trip] == [("1000", "1001", "1002"), ("1001", "1002", "1003"),
                                                      ("1004", "1005", "1006")]
    item = TripletDataset(ds, "train", 64, 64, flip=False)[0]
    assert item["images"].shape == (3, 3, 64, 64) and item["images"].dtype == torch.float32
    assert float(item["images"].max()) <= 1.0


def test_crop_resize_flip_intrinsics_as_released():
    """transforms/cv2_transforms.py: crop c -= offset, ResizeWithIntrinsic K[0] *= sx, K[1] *= sy (principal
    point c * s), RandomHorizontalFlipWithIntrinsic cx -> W - cx."""
    K = np.array([[100.0, 0, 60.0], [0, 100.0, 40.0], [0, 0, 1]])
    rgb = np.zeros((90, 130, 3), np.uint8)
    _, K2 = prepare_image(rgb, K, Crop(10, 5, 120, 80), 60, 40)
    np.testing.assert_array_equal(K2, [[50.0, 0, 25.0], [0, 50.0, 17.5], [0, 0, 1]])  # (60 - 10) / 2, (40 - 5) / 2
    np.testing.assert_array_equal(flip_intrinsics(K2, 60), [[50.0, 0, 35.0], [0, 50.0, 17.5], [0, 0, 1]])
    _, K3 = prepare_image(rgb, K, None, 65, 30)  # 130x90 -> 65x30: sx = 0.5, sy = 1/3
    np.testing.assert_allclose(K3, [[50.0, 0, 30.0], [0, 100 / 3, 40 / 3], [0, 0, 1]], rtol=1e-15)
    with pytest.raises(NightbenchError, match="unknown intrinsics rule"):
        flip_intrinsics(K2, 60, "centre")


def test_resized_and_flipped_sample_intrinsics(tmp_path):
    """A training sample of a 96x64 frame (fx = fy = 50, cx = 47.5, cy = 31.5) at 64x64: cx = 47.5 * 2/3, and
    64 - that when flipped (release); (47.5 + 0.5) * 2/3 - 0.5 and 63 - that under pixel-centre."""
    ds = _two_run_dataset(tmp_path)
    plain = TripletDataset(ds, "train", 64, 64, flip=False)[0]["K"].numpy().astype(np.float64)
    np.testing.assert_allclose(plain, [[100 / 3, 0, 47.5 * 2 / 3], [0, 50, 31.5], [0, 0, 1]], rtol=1e-6)
    a = TripletDataset(ds, "train", 64, 64, flip=True, seed=3)
    i = next(i for i in range(len(a)) if draw(3, 0, i) < 0.5)  # a flipped sample
    assert float(a[i]["K"][0, 2]) == pytest.approx(64 - 47.5 * 2 / 3, rel=1e-6)
    pc = TripletDataset(ds, "train", 64, 64, flip=True, seed=3, intrinsics="pixel-centre")
    assert float(pc[i]["K"][0, 2]) == pytest.approx(63 - (48 * 2 / 3 - 0.5), rel=1e-6)
    j = next(j for j in range(len(a)) if draw(3, 0, j) >= 0.5)
    assert float(pc[j]["K"][0, 2]) == pytest.approx(48 * 2 / 3 - 0.5, rel=1e-6)


def test_crop_resize_intrinsics_follow_the_pixels():
    """The pixel-centre rule is exact geometry: a projected point lands on its pixels after crop, resize, flip."""
    K = np.array([[100.0, 0, 60.0], [0, 100.0, 40.0], [0, 0, 1]])
    rgb = np.zeros((90, 130, 3), np.uint8)
    # a 3D point and its pixel in the original image
    X = np.array([0.3, -0.1, 2.0])
    u, v = (K @ X)[:2] / X[2]
    rgb[int(round(v)) - 1:int(round(v)) + 2, int(round(u)) - 1:int(round(u)) + 2] = 255
    crop = Crop(10, 5, 120, 80)
    img, K2 = prepare_image(rgb, K, crop, 60, 40, rule="pixel-centre")
    assert img.shape == (40, 60, 3)
    u2, v2 = (K2 @ X)[:2] / X[2]
    ys, xs = np.nonzero(img[..., 0])
    wts = img[ys, xs, 0].astype(float)
    assert np.average(xs, weights=wts) == pytest.approx(u2, abs=0.3)
    assert np.average(ys, weights=wts) == pytest.approx(v2, abs=0.3)
    # flip: the mirrored point (-X) projects to W - 1 - u under the flipped intrinsics
    Kf = flip_intrinsics(K2, 60, "pixel-centre")
    uf = (Kf @ (X * [-1, 1, 1]))[0] / X[2]
    assert uf == pytest.approx(60 - 1 - u2)
    with pytest.raises(NightbenchError, match="smaller than the training crop"):
        prepare_image(rgb[:50], K, crop, 60, 40)


def test_flip_is_consistent_and_deterministic(tmp_path):
    ds = _two_run_dataset(tmp_path)
    a = TripletDataset(ds, "train", 64, 64, flip=True, seed=3)
    plain = TripletDataset(ds, "train", 64, 64, flip=False)
    flips = []
    for i in range(len(a)):
        it, ref = a[i], plain[i]
        flipped = not torch.equal(it["images"], ref["images"])
        flips.append(flipped)
        if flipped:
            torch.testing.assert_close(it["images"], ref["images"].flip(-1))
            assert float(it["K"][0, 2]) == pytest.approx(64 - float(ref["K"][0, 2]))
        assert draw(3, 0, i) == draw(3, 0, i)
    again = TripletDataset(ds, "train", 64, 64, flip=True, seed=3)
    assert all(torch.equal(again[i]["images"], a[i]["images"]) for i in range(len(a)))
    fr = FrameDataset(ds, "train", 64, 64, flip=False)
    assert len(fr) == 7 and fr[0]["image"].shape == (3, 64, 64)
    with pytest.raises(NightbenchError, match="multiple of 32"):
        TripletDataset(ds, "train", 64, 32)


def test_epoch_batches_deterministic_and_sharded():
    b0 = epoch_batches(23, 4, epoch=2, seed=1)
    assert b0 == epoch_batches(23, 4, epoch=2, seed=1) and b0 != epoch_batches(23, 4, epoch=3, seed=1)
    assert len(b0) == 5 and all(len(b) == 4 for b in b0)
    r0, r1 = epoch_batches(23, 2, 0, 0, rank=0, world=2), epoch_batches(23, 2, 0, 0, rank=1, world=2)
    assert len(r0) == len(r1) == 5
    flat0, flat1 = sum(r0, []), sum(r1, [])
    assert not set(flat0) & set(flat1) and len(set(flat0 + flat1)) == 20
    assert reference_batch(10, 4, 7, 0) == reference_batch(10, 4, 7, 0)


def test_recipes_and_overrides():
    rc, ns = load_recipe("rc"), load_recipe("ns")
    keys = ["width", "height", "batch_size", "mcie_sigma", "sbm_epsilon"]
    assert [rc[k] for k in keys] == [576, 320, 8, 0.008, 10]
    assert [ns[k] for k in keys] == [768, 384, 4, 0.004, 20]
    assert rc["g_weight"] == rc["d_weight"] == 2.5e-4 and ns["g_weight"] == 4e-4
    # every result-changing key of the released configs (configs/rnw_rc.yaml, rnw_ns.yaml, mono2_ns_day.yaml)
    assert (rc["lr"], rc["warmup_iters"], rc["lr_decay_epochs"], rc["lr_decay"], rc["epochs"]) == (1e-4, 0, [15],
                                                                                                  0.5, 20)
    for r in (rc, ns):
        assert (r["encoder_layers"], r["pose_layers"], r["scales"], r["min_depth"], r["max_depth"]) == (
            50, 18, [0, 1, 2, 3, 4], 0.1, 100.0)
        assert (r["smoothness"], r["mcie"], r["sbm"], r["pbr"], r["pbr_coords"], r["automask"]) == (
            1e-3, True, True, True, True, True)
        assert (r["pool_size"], r["sbm_beta"], r["input_order"], r["pretrained"], r["pose_pretrained"]) == (
            50, 0.98, "bgr", "imagenet", "imagenet")
        assert (r["published_world_size"], r["epoch_checkpoint_every"], r["num_workers"]) == (4, 2, 4)
        assert (r["intrinsics"], r["day_model_bn"]) == ("release", "batch")
    assert ns["day"] == {"batch_size": 8} and rc["day"] == {}
    r = apply_overrides(rc, ["width=192", "epochs=1", "lr=1e-3", "flip=false", "max_steps=5"])
    assert (r["width"], r["epochs"], r["lr"], r["flip"], r["max_steps"]) == (192, 1, 1e-3, False, 5)
    for bad in ["nokey=1", "width=abc", "flip=3", "width"]:
        with pytest.raises(NightbenchError):
            apply_overrides(rc, [bad])
    day = resolve("rc", [], mode="day")  # mono2_*_day: MCIE on, no SBM, no PBR
    assert day["mcie"] and not (day["sbm"] or day["pbr"]) and "day" not in day
    assert resolve("ns", [], mode="day")["batch_size"] == 8 and resolve("ns", [], mode="rnw")["batch_size"] == 4
    assert resolve("ns", ["batch_size=2"], mode="day")["batch_size"] == 2  # --set wins over the day keys
    assert not resolve("rc", ["mcie=false"], mode="day")["mcie"]
    for name, switches in ABLATIONS.items():
        r = resolve("ns", [], mode="rnw", ablation=name)
        assert all(r[k] == v for k, v in switches.items())
    with pytest.raises(NightbenchError):
        resolve("nope")
    with pytest.raises(NightbenchError):
        resolve("rc", [], mode="day", ablation="full")


def _png(path, h, w, seed):
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    cv2.imwrite(str(path), cv2.resize(rng.integers(0, 255, (h // 16, w // 16, 3), dtype=np.uint8), (w, h)))


def test_rnw_robotcar_layout_runs_and_crop(tmp_path):
    root = tmp_path / "rc"
    ids = [str(1000 + k) for k in range(6)]
    for k, i in enumerate(ids):
        _png(root / "rgb" / f"{i}.png", 960, 1280, k)
    (root / "depth").mkdir()
    np.save(root / "depth" / f"{ids[-1]}_depth.npy", np.ones((640, 1152), np.float32))
    (root / "test_split.txt").write_text(f"{ids[-1]}\n")
    (root / "train_split.txt").write_text("\n".join(ids[:3] + ["-----"] + ids[3:5]) + "\n")
    K = np.array([[983.0, 0, 643.0], [0, 983.0, 493.0], [0, 0, 1]])
    np.save(root / "intrinsic.npy", K)
    ds = open_dataset(root)
    assert train_split_name(ds, "night") == "train"
    assert training_crop(ds) == Crop(64, 160, 1152, 640)
    data = TripletDataset(ds, "train", 576, 320, flip=False)
    assert len(data) == 1  # runs [1000 1001 1002] and [1003 1004]: one triplet, none across the dash line
    item = data[0]
    assert item["images"].shape == (3, 3, 320, 576)
    # crop then halve as datasets/robot_car.py: fx 983 -> 491.5, cx (643 - 64) * 0.5, cy (493 - 160) * 0.5
    np.testing.assert_allclose(item["K"].numpy()[:2], [[491.5, 0, (643 - 64) * 0.5], [0, 491.5, (493 - 160) * 0.5]],
                               rtol=1e-6)


def test_rnw_nuscenes_layout_picks_the_stage_split(tmp_path):
    root = tmp_path / "ns"
    (root / "splits").mkdir(parents=True)
    for cond in ["day", "night"]:
        tok = f"scene_{cond}"
        names = [f"n008__CAM_FRONT__{1000 + k}.jpg" for k in range(4)]
        for k, n in enumerate(names):
            _png(root / "sequences" / tok / n, 64, 128, k)
        (root / "sequences" / tok / "file_list.txt").write_text("\n".join(names) + "\n")
        np.save(root / "sequences" / tok / "intrinsic.npy", np.array([[60.0, 0, 63.5], [0, 60.0, 31.5], [0, 0, 1]]))
        (root / "splits" / f"{cond}_train_split.txt").write_text(tok + "\n")
        (root / "splits" / f"{cond}_test_split.txt").write_text("")
    (root / "test" / "gt").mkdir(parents=True)
    ds = open_dataset(root)
    assert train_split_name(ds, "night") == "night_train" and train_split_name(ds, "day") == "day_train"
    with pytest.raises(NightbenchError, match="no unique training split"):
        train_split_name(ds)
    assert training_crop(ds) is None
    data = TripletDataset(ds, "night_train", 128, 64, flip=False)
    assert len(data) == 2 and data[0]["images"].shape == (3, 3, 64, 128)


def test_learning_rate_schedule():
    from nightbench.train.loop import learning_rate
    from nightbench.train.recipes import Recipe

    rc = Recipe.from_mapping(resolve("rc"))  # the released schedule: 1e-4, halved from the 0-based epoch 15 on
    assert learning_rate(rc, 0, 0) == pytest.approx(1e-4) == learning_rate(rc, 10_000, 14)
    assert learning_rate(rc, 10_000, 15) == pytest.approx(5e-5) == learning_rate(rc, 10_000, 19)
    paper = Recipe.from_mapping(resolve("rc", ["warmup_iters=500"]))  # the paper's text: 3e-5 warmed to 1e-4
    assert learning_rate(paper, 0, 0) == pytest.approx(3e-5)
    assert learning_rate(paper, 250, 0) == pytest.approx(6.5e-5)
    assert learning_rate(paper, 500, 0) == pytest.approx(1e-4) == learning_rate(paper, 10_000, 14)


def test_image_cache_serves_the_same_frames_within_its_budget(tmp_path, monkeypatch):
    import nightbench.train.data as data_mod

    ds = _two_run_dataset(tmp_path)
    reads = []
    real_read = data_mod.read_rgb
    monkeypatch.setattr(data_mod, "read_rgb", lambda path: reads.append(path) or real_read(path))
    plain = TripletDataset(ds, "train", 64, 64, flip=True, seed=5)
    frame_bytes = 64 * 64 * 3
    cached = TripletDataset(ds, "train", 64, 64, flip=True, seed=5, cache_mb=4.5 * frame_bytes / 2 ** 20)
    for epoch in range(2):
        plain.set_epoch(epoch)
        cached.set_epoch(epoch)
        for i in range(len(plain)):
            a, b = plain[i], cached[i]
            assert torch.equal(a["images"], b["images"]) and torch.equal(a["K"], b["K"])
    assert len(cached.cache) == 4  # 4.5 frames of budget: the first four distinct frames stay
    # items (0,1,2), (1,2,3), (4,5,6) over two epochs: the plain dataset reads 2 x 9 frames; the cached one each of
    # the 7 frames once, plus frames 4, 5, 6 (over budget) again in the second epoch
    assert len(reads) == 18 + 7 + 3
    none = TripletDataset(ds, "train", 64, 64, cache_mb=0)
    none[0]
    assert none.cache == {}


def test_grad_scaler_works_on_torch_before_2_3(monkeypatch):
    """torch.amp.GradScaler arrived in torch 2.3; the package accepts torch >= 2.1, whose scaler is
    torch.cuda.amp.GradScaler."""
    import warnings

    from nightbench.train.loop import grad_scaler

    assert isinstance(grad_scaler(False), torch.amp.GradScaler)
    monkeypatch.delattr(torch.amp, "GradScaler")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # newer torch deprecates the old name
        old = grad_scaler(False)
    assert isinstance(old, torch.cuda.amp.GradScaler) and not old.is_enabled()
