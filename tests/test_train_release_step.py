"""One full RNW step (generator + discriminator) equals the released step, restated here from RNW's released code
(``models/rnw.py`` training_step, ``models/disp_net.py`` predict_poses, ``models/utils.py``, ``models/layers.py``,
``components/layers.py`` get_smooth_loss, ``transforms/cv2_transforms.py`` EqualizeHist, ``utils/ewma.py``,
``models/gan.py`` GANLoss('lsgan'), ``components/util.py`` ImagePool) with the same weights, batch and tie noise:
losses to 1e-5 relative, every gradient of the depth, pose and discriminator networks to 1e-4 relative L2, and the
BatchNorm buffers of the pose network (two calls) and of the day network (batch statistics, as the released day
model under Lightning 1.x's per-epoch ``.train()``) after the step.

What the restatement cannot check: the networks' own definitions (the reference calls nightbench's networks, whose
structure ``tests/test_models_nets.py`` pins against the release) and Lightning/DDP plumbing.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from support.rnw_toy import SMALL, write_rnw_toy

from nightbench.datasets.dataset import open_dataset
from nightbench.errors import NightbenchError
from nightbench.train import distributed as dist_
from nightbench.train.data import collate, reference_batch
from nightbench.train.loop import Trainer
from nightbench.train.recipes import resolve

pytestmark = pytest.mark.usefixtures("one_torch_thread")

@pytest.fixture(scope="module")
def toy(module_dir):
    return write_rnw_toy(module_dir)


# --- the released step, restated ------------------------------------------------------------------------------
def equalize_hist_map(channel: np.ndarray, limit: float) -> np.ndarray:
    """EqualizeHist.get_color_map of one uint8 channel -> uint8 (256,) (masked-array arithmetic as released)."""
    hist, _ = np.histogram(channel.flatten(), 256, [0, 256])
    limit_pixels = int(channel.size * limit)
    overflow = np.sum(np.clip(hist - limit_pixels, 0, None))
    hist = np.clip(hist, 0, limit_pixels) + int(np.round(overflow / 256.0))
    cdf = np.ma.masked_equal(hist.cumsum(), 0)
    cdf = (cdf - cdf.min()) * 255 / (cdf.max() - cdf.min())
    return np.ma.filled(cdf, 0).astype(np.uint8)


def color_equ(frames: torch.Tensor, target: torch.Tensor, limit: float) -> torch.Tensor:
    """pack_data's color_equ at scale 0: the target's per-channel map applied to ``frames`` (B, 3, H, W)."""
    out = []
    for f, t in zip(frames, target):
        f8 = np.round(f.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
        t8 = np.round(t.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
        maps = [equalize_hist_map(t8[..., c], limit) for c in range(3)]
        out.append(torch.from_numpy(np.stack([maps[c][f8[..., c]] for c in range(3)], -1)).permute(2, 0, 1))
    return torch.stack(out).float() / 255


def transformation_from_parameters(axisangle: torch.Tensor, translation: torch.Tensor, invert: bool) -> torch.Tensor:
    """models/utils.py: Rodrigues with axis = v / (|v| + 1e-7), then T(t) R or R^T T(-t)."""
    angle = torch.norm(axisangle, 2, 1, True)
    x, y, z = (axisangle / (angle + 1e-7)).unbind(1)
    ca, sa = torch.cos(angle)[:, 0], torch.sin(angle)[:, 0]
    C = 1 - ca
    R = torch.zeros(axisangle.shape[0], 4, 4)
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = x * x * C + ca, x * y * C - z * sa, z * x * C + y * sa
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = x * y * C + z * sa, y * y * C + ca, y * z * C - x * sa
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = z * x * C - y * sa, y * z * C + x * sa, z * z * C + ca
    R[:, 3, 3] = 1
    t = -translation if invert else translation
    T = torch.eye(4).repeat(axisangle.shape[0], 1, 1)
    T[:, :3, 3] = t
    return R.transpose(1, 2) @ T if invert else T @ R


def warp(src: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """Backproject + Project (models/layers.py) and grid_sample(border, align_corners=False) (models/rnw.py)."""
    b, _, h, w = depth.shape
    xs, ys = np.meshgrid(range(w), range(h), indexing="xy")
    pix = torch.from_numpy(np.stack([xs.ravel(), ys.ravel(), np.ones(h * w)]).astype(np.float32))[None]
    cam = depth.view(b, 1, -1) * (torch.inverse(K)[:, :3, :3] @ pix.repeat(b, 1, 1))
    cam = torch.cat([cam, torch.ones(b, 1, h * w)], 1)
    p = (K @ T)[:, :3, :] @ cam
    xy = (p[:, :2] / (p[:, 2:3] + 1e-7)).view(b, 2, h, w).permute(0, 2, 3, 1).clone()
    xy[..., 0] /= w - 1
    xy[..., 1] /= h - 1
    return F.grid_sample(src, (xy - 0.5) * 2, padding_mode="border", align_corners=False)


def reprojection(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """compute_reprojection_loss: 0.85 SSIM (models/layers.py) + 0.15 robust_l1 (models/utils.py)."""
    pool, pad = torch.nn.AvgPool2d(3, 1), torch.nn.ReflectionPad2d(1)
    x, y = pad(pred), pad(target)
    mu_x, mu_y = pool(x), pool(y)
    sx, sy, sxy = pool(x ** 2) - mu_x ** 2, pool(y ** 2) - mu_y ** 2, pool(x * y) - mu_x * mu_y
    ssim_n = (2 * mu_x * mu_y + 0.01 ** 2) * (2 * sxy + 0.03 ** 2)
    ssim_d = (mu_x ** 2 + mu_y ** 2 + 0.01 ** 2) * (sx + sy + 0.03 ** 2)
    ssim = torch.clamp((1 - ssim_n / ssim_d) / 2, 0, 1).mean(1, True)
    l1 = torch.sqrt((target - pred) ** 2 + 1e-3 ** 2).mean(1, True)
    return 0.85 * ssim + 0.15 * l1


def smooth_loss(disp: torch.Tensor, img: torch.Tensor) -> torch.Tensor:
    """components/layers.py get_smooth_loss."""
    gx, gy = (disp[:, :, :, :-1] - disp[:, :, :, 1:]).abs(), (disp[:, :, :-1, :] - disp[:, :, 1:, :]).abs()
    ix = (img[:, :, :, :-1] - img[:, :, :, 1:]).abs().mean(1, keepdim=True)
    iy = (img[:, :, :-1, :] - img[:, :, 1:, :]).abs().mean(1, keepdim=True)
    return (gx * torch.exp(-ix)).mean() + (gy * torch.exp(-iy)).mean()


def disp_losses(r: dict, disps: dict, poses: dict, frames: dict, K: torch.Tensor, noise: torch.Generator,
                ewma: list) -> tuple[torch.Tensor, torch.Tensor]:
    """compute_disp_losses with use_equ, automask and the static mask: (reconstruction, smoothness) sums."""
    equ = {f: color_equ(frames[f], frames[0], r["mcie_sigma"]) for f in (0, -1, 1)}
    target, (h, w) = equ[0], equ[0].shape[-2:]
    rec, smo = 0.0, 0.0
    for s in range(5):
        disp = F.interpolate(disps[s], [h, w], mode="bilinear", align_corners=False)
        depth = 1 / (1 / 100 + (1 / 0.1 - 1 / 100) * disp)
        warped = {f: warp(equ[f], depth, K, poses[f]) for f in (-1, 1)}
        with torch.no_grad():
            for f in (-1, 1):
                diff = torch.flatten((equ[f] - target).abs().mean(1), 1)
                q = torch.quantile(diff, r["sbm_epsilon"] / 100, dim=1).mean()
                ewma[0] = q if ewma[0] is None else 0.98 * ewma[0] + (1 - 0.98) * q
        tie = 1e-5 * torch.randn((target.shape[0], 2, h, w), generator=noise)  # nightbench's draw of the ties
        losses = []
        for k, f in enumerate((-1, 1)):
            identity = reprojection(equ[f], target) + tie[:, k:k + 1]
            losses.append(identity * ((equ[f] - target).abs().mean(1, True) > ewma[0]).float())
        losses += [reprojection(warped[f], target) for f in (-1, 1)]
        rec = rec + torch.min(torch.cat(losses, 1), 1)[0].mean() / 5
        d = disps[s] / (disps[s].mean(2, True).mean(3, True) + 1e-7)
        color = target if s == 0 else F.interpolate(target, d.shape[-2:], mode="area")
        smo = smo + r["smoothness"] * smooth_loss(d, color) / 2 ** s / 5
    return rec, smo


def released_step(r: dict, nets: dict, batch: dict, day_images: torch.Tensor, noise: torch.Generator) -> dict:
    """training_step: G = disp losses + G_weight L_G (D frozen), then D_weight L_D on the day model's (batch
    statistics, no gradient) vs the pooled night disparities (an empty pool returns them). Returns losses and
    gradients {net: [grad per parameter]}."""
    depth, pose, disc, day = nets["depth"], nets["pose"], nets["disc"], nets["day"]
    frames = {-1: batch["images"][:, 0], 0: batch["images"][:, 1], 1: batch["images"][:, 2]}
    K = torch.eye(4).repeat(frames[0].shape[0], 1, 1)
    K[:, :3, :3] = batch["K"]
    disps = depth(frames[0])
    [(aa_p, t_p)] = pose(torch.cat([frames[-1], frames[0]], 1))  # one call per pair
    [(aa_n, t_n)] = pose(torch.cat([frames[0], frames[1]], 1))
    poses = {-1: transformation_from_parameters(aa_p, t_p, True), 1: transformation_from_parameters(aa_n, t_n, False)}
    ewma = [None]
    rec, smo = disp_losses(r, disps, poses, frames, K, noise, ewma)
    with torch.no_grad():
        day_disp = day.train()(day_images)[0]
    night = disps[0] / disps[0].mean(dim=3, keepdim=True).mean(dim=2, keepdim=True)
    day_disp = day_disp / day_disp.mean(dim=3, keepdim=True).mean(dim=2, keepdim=True)
    hw = [torch.arange(64).view(1, 1, 64, 1).repeat(2, 1, 1, 64) / 63,
          torch.arange(64).view(1, 1, 1, 64).repeat(2, 1, 64, 1) / 63]
    g_loss = ((disc.net(torch.cat([*hw, night], 1)) - 1) ** 2).mean()
    loss = g_loss * r["g_weight"] + rec + smo
    g_params = list(depth.parameters()) + list(pose.parameters())
    grads = torch.autograd.grad(loss, g_params)
    d_loss = ((disc.net(torch.cat([*hw, day_disp], 1)) - 1) ** 2).mean() + \
        (disc.net(torch.cat([*hw, night.detach()], 1)) ** 2).mean()
    n_depth = len(list(depth.parameters()))
    return {"loss": float(loss.detach()), "photometric": float(rec.detach()), "smoothness": float(smo.detach()),
            "g_loss": float(g_loss.detach()), "d_loss": float(d_loss.detach()), "sbm_threshold": float(ewma[0]),
            "grads": {"depth": grads[:n_depth], "pose": grads[n_depth:],
                      "disc": torch.autograd.grad(r["d_weight"] * d_loss, list(disc.parameters()))}}


# --- the tests ----------------------------------------------------------------------------------------------------
def _trainer(toy, tmp_path, *extra: str) -> Trainer:
    recipe = resolve("rc", SMALL + list(extra), mode="rnw")
    return Trainer(recipe, open_dataset(toy["night"]), tmp_path / "run", dist_.setup("cpu"),
                   open_dataset(toy["day"]), toy["day_model"], progress=False)


def test_one_rnw_step_equals_the_released_step(toy, tmp_path):
    trainer = _trainer(toy, tmp_path)
    assert trainer.recipe["day_model_bn"] == "batch" and trainer.recipe["intrinsics"] == "release"
    batch = collate([trainer.data[0], trainer.data[1]])
    idx = reference_batch(len(trainer.day_data), 2, trainer.step, trainer.seed, 0)
    day_images = torch.stack([trainer.day_data[i]["image"] for i in idx])
    nets = {k: copy.deepcopy(getattr(trainer, a)).train() for k, a in
            [("depth", "depth"), ("pose", "pose"), ("disc", "disc"), ("day", "day_net")]}
    noise = torch.Generator().set_state(trainer.noise.get_state())
    out = trainer.train_step(batch)
    ref = released_step(trainer.recipe, nets, batch, day_images, noise)
    for key in ("loss", "photometric", "smoothness", "g_loss", "d_loss", "sbm_threshold"):
        assert out[key] == pytest.approx(ref[key], rel=1e-5), key
    worst = 0.0
    for name in ("depth", "pose", "disc"):
        params = list(getattr(trainer, name).parameters())
        assert len(params) == len(ref["grads"][name])
        for p, g in zip(params, ref["grads"][name]):
            err = float((p.grad - g).norm() / g.norm().clamp_min(1e-30))
            worst = max(worst, err)
            assert err < 1e-4, (name, p.shape, err)
    print(f"worst relative L2 gradient difference: {worst:.2e}")
    for mine, theirs in [(trainer.pose, nets["pose"]), (trainer.day_net, nets["day"])]:  # BN buffers moved alike
        for (k, a), b in zip(mine.named_buffers(), theirs.buffers()):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7, msg=k)
    assert int(trainer.pose.encoder.bn1.num_batches_tracked) == 2  # one update per pair
    assert int(trainer.day_net.encoder.bn1.num_batches_tracked) == 1  # batch statistics, buffers updated


def test_day_model_batchnorm_modes(toy, tmp_path):
    """day_model_bn: batch (default) normalises the day batch with its own statistics and moves the running
    buffers (no gradients); frozen keeps eval mode and the buffers."""
    trainer = _trainer(toy, tmp_path / "frozen", "day_model_bn=frozen")
    assert trainer.day_bn == "frozen"
    idx = reference_batch(len(trainer.day_data), 2, 0, trainer.seed, 0)
    images = torch.stack([trainer.day_data[i]["image"] for i in idx])
    twin = copy.deepcopy(trainer.day_net)
    for mode in ("frozen", "batch"):
        trainer.day_bn = mode
        before = {k: v.clone() for k, v in trainer.day_net.named_buffers()}
        with torch.no_grad():
            expected = copy.deepcopy(twin).train(mode == "batch")(images)[0]
        torch.testing.assert_close(trainer._reference_disparity(2), expected)
        moved = [k for k, v in trainer.day_net.named_buffers() if not torch.equal(before[k], v)]
        assert (mode == "batch") == ("encoder.bn1.running_mean" in moved), (mode, moved)
        assert all(p.grad is None and not p.requires_grad for p in trainer.day_net.parameters())
    assert not torch.allclose(twin.eval()(images)[0], expected)  # the two modes give other references
    state = trainer.state_dict()["day_bn"]  # last.pt keeps the moved buffers, so a resumed run continues them
    assert state["encoder.bn1.running_mean"].equal(dict(trainer.day_net.named_buffers())["encoder.bn1.running_mean"])
    with pytest.raises(NightbenchError, match="unknown day_model_bn 'eval' \\(choose batch or frozen\\)"):
        _trainer(toy, tmp_path / "bad", "day_model_bn=eval")
