"""Losses of the RNW baseline: photometric (SSIM + L1), minimum reprojection with auto-mask and SBM,
edge-aware smoothness, and the LSGAN losses of PBR."""

from __future__ import annotations

import torch
from kornia.metrics import ssim

ALPHA = 0.85


def photometric_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L_pe = alpha/2 * (1 - SSIM) + (1 - alpha) * |pred - target|, averaged over channels -> (B, 1, H, W).

    SSIM is kornia's with a 3x3 window (monodepth2 uses 3x3 too)."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    s = ssim(pred, target, 3, padding="same").mean(1, keepdim=True)
    return ALPHA * (1 - s) / 2 + (1 - ALPHA) * l1


def min_reprojection(reprojection: list[torch.Tensor], identity: list[torch.Tensor] | None,
                     identity_masks: list[torch.Tensor] | None = None,
                     noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel minimum over sources of the reprojection errors, with auto-mask: the identity errors (unwarped
    sources) compete in the same minimum. SBM: where ``identity_masks`` is 0, the identity term is zeroed so the
    minimum (0) removes the pixel. Returns (loss map (B, 1, H, W), mask of pixels won by a reprojection term).
    ``noise`` (shape of the identity stack) breaks ties as monodepth2 does (1e-5 * randn)."""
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
    """Edge-aware smoothness on mean-normalised disparity: |dx d| exp(-|dx I|) + |dy d| exp(-|dy I|).

    disp (B, 1, H, W), image (B, 3, H, W) at the same resolution -> scalar."""
    d = disp / disp.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)
    dx = (d[..., :, :-1] - d[..., :, 1:]).abs()
    dy = (d[..., :-1, :] - d[..., 1:, :]).abs()
    ix = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    iy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def lsgan_d_loss(score_real: torch.Tensor, score_fake: torch.Tensor) -> torch.Tensor:
    """L_D = 1/2 E[(D(real) - 1)^2] + 1/2 E[D(fake)^2] (real = reference depth D_r, fake = D_t)."""
    return 0.5 * ((score_real - 1) ** 2).mean() + 0.5 * (score_fake ** 2).mean()


def lsgan_g_loss(score_fake: torch.Tensor) -> torch.Tensor:
    """L_G = 1/2 E[(D(fake) - 1)^2]."""
    return 0.5 * ((score_fake - 1) ** 2).mean()
