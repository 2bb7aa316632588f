"""Losses of the RNW baseline as its released ``models/rnw.py`` computes them: photometric error
(0.85 SSIM + 0.15 robust L1), minimum reprojection with auto-mask and SBM, edge-aware smoothness of the
mean-normalised disparity, and PBR's LSGAN terms."""

from __future__ import annotations

import torch
import torch.nn.functional as F

SSIM_WEIGHT = 0.85
ROBUST_EPS = 1e-3
C1, C2 = 0.01 ** 2, 0.03 ** 2


class SSIMTarget:
    """What SSIM needs of the target alone (B, C, H, W): its reflect-padded copy, local mean and variance. A step
    compares one target with ten or more images; computing these once gives the same numbers bit for bit."""

    def __init__(self, y: torch.Tensor):
        self.image = y
        self.padded = F.pad(y, (1, 1, 1, 1), mode="reflect")
        self.mu = F.avg_pool2d(self.padded, 3, 1)
        self.sigma = F.avg_pool2d(self.padded * self.padded, 3, 1) - self.mu ** 2
        self.mu_sq = self.mu ** 2


def ssim_distance(x: torch.Tensor, y: torch.Tensor | SSIMTarget) -> torch.Tensor:
    """clamp((1 - SSIM) / 2, 0, 1) per pixel and channel (B, C, H, W): 3x3 mean filters on reflect-padded images
    (RNW's ``models/layers.py`` SSIM, as monodepth2). ``y`` may be an :class:`SSIMTarget` made once per target."""
    t = y if isinstance(y, SSIMTarget) else SSIMTarget(y)
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    mu_x = F.avg_pool2d(x, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x ** 2
    sigma_xy = F.avg_pool2d(x * t.padded, 3, 1) - mu_x * t.mu
    n = (2 * mu_x * t.mu + C1) * (2 * sigma_xy + C2)
    d = (mu_x ** 2 + t.mu_sq + C1) * (sigma_x + t.sigma + C2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def robust_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """sqrt((pred - target)^2 + 1e-3^2) per pixel and channel (a differentiable L1)."""
    return torch.sqrt((pred - target) ** 2 + ROBUST_EPS ** 2)


def photometric_error(pred: torch.Tensor, target: torch.Tensor | SSIMTarget) -> torch.Tensor:
    """L_pe = 0.85 * clamp((1 - SSIM) / 2) + 0.15 * robust L1, each averaged over channels -> (B, 1, H, W).
    ``target`` may be an :class:`SSIMTarget` (the same numbers, its statistics computed once)."""
    image = target.image if isinstance(target, SSIMTarget) else target
    return (SSIM_WEIGHT * ssim_distance(pred, target).mean(1, keepdim=True)
            + (1 - SSIM_WEIGHT) * robust_l1(pred, image).mean(1, keepdim=True))


def min_reprojection(reprojection: list[torch.Tensor], identity: list[torch.Tensor] | None,
                     identity_masks: list[torch.Tensor] | None = None,
                     noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel minimum over sources of the reprojection errors, with auto-mask: the identity errors (unwarped
    sources) compete in the same minimum. SBM: where ``identity_masks`` is 0, the identity term is zeroed so the
    minimum (0) removes the pixel. Returns (loss map (B, 1, H, W), mask of pixels won by a reprojection term).
    ``noise`` (shape of the identity stack) breaks ties: 1e-5 * randn, added before the SBM mask as in RNW."""
    rep = torch.cat(reprojection, 1)
    if identity is None:
        loss, _ = rep.min(1, keepdim=True)
        return loss, torch.ones_like(loss)
    idt = torch.cat(identity, 1)
    if noise is not None:
        idt = idt + noise
    if identity_masks is not None:
        idt = idt * torch.cat(identity_masks, 1)
    both = torch.cat([idt, rep], 1)
    loss, idx = both.min(1, keepdim=True)
    return loss, (idx >= idt.shape[1]).to(loss.dtype)


def smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness of d = disp / (mean(disp) + 1e-7): mean |dx d| exp(-|dx I|) + mean |dy d| exp(-|dy I|),
    image gradients averaged over channels. disp (B, 1, H, W), image (B, 3, H, W) at the same resolution -> scalar."""
    d = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    dx = (d[..., :, :-1] - d[..., :, 1:]).abs()
    dy = (d[..., :-1, :] - d[..., 1:, :]).abs()
    ix = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    iy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def lsgan_d_loss(score_real: torch.Tensor, score_fake: torch.Tensor) -> torch.Tensor:
    """L_D = E[(D(real) - 1)^2] + E[D(fake)^2] (pix2pix GANLoss('lsgan'): mean squared error to 1 and 0)."""
    return ((score_real - 1) ** 2).mean() + (score_fake ** 2).mean()


def lsgan_g_loss(score_fake: torch.Tensor) -> torch.Tensor:
    """L_G = E[(D(fake) - 1)^2]."""
    return ((score_fake - 1) ** 2).mean()
