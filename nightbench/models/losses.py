"""Losses of the RNW baseline as its released ``models/rnw.py`` computes them: photometric error
(0.85 SSIM + 0.15 robust L1), minimum reprojection with auto-mask and SBM, edge-aware smoothness of the
mean-normalised disparity, and PBR's LSGAN terms."""

from __future__ import annotations

import torch
import torch.nn.functional as F

SSIM_WEIGHT = 0.85
ROBUST_EPS = 1e-3
C1, C2 = 0.01 ** 2, 0.03 ** 2


# the 3x3 window's offsets in the order F.avg_pool2d's CPU kernel adds them (row-major)
_WINDOW = tuple((a, b) for a in range(3) for b in range(3))


def _shifted_sum(x: torch.Tensor) -> torch.Tensor:
    """(..., H + 2, W + 2) -> (..., H, W): the sum of the nine 3x3-shifted windows of ``x``, added in row-major
    window order one whole slice at a time (each addition a vectorised pass over the map)."""
    h, w = x.shape[-2] - 2, x.shape[-1] - 2
    s = x[..., 0:h, 0:w] + x[..., 0:h, 1:w + 1]
    for a, b in _WINDOW[2:]:
        s += x[..., a:a + h, b:b + w]
    return s


class _BoxMean3(torch.autograd.Function):
    """F.avg_pool2d(x, 3, 1) (x: (B, C, H + 2, W + 2) -> (B, C, H, W)) computed as nine shifted slices.

    Forward: CPU avg_pool2d sums each window in row-major order from zero and divides by 9; the same additions in
    the same order, done slice by slice, give the same floats. Backward: avg_pool2d_backward adds grad / 9 into
    each input pixel from the outputs covering it, in the outputs' row-major order; the transposed filter (nine
    shifted slices of the zero-padded grad / 9, in the same order) gives the same floats. Bit for bit against
    avg_pool2d in float32 and float64 (tests/test_train_speed.py), about 7x faster at the rc input on one core:
    avg_pool2d's CPU kernel walks each window scalar by scalar."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return _shifted_sum(x) / 9

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        return _shifted_sum(F.pad(grad / 9, (2, 2, 2, 2)))


def mean_filter3(x: torch.Tensor, exact_fast: bool = True) -> torch.Tensor:
    """3x3 mean filter without padding, (B, C, H + 2, W + 2) -> (B, C, H, W): F.avg_pool2d(x, 3, 1).

    With ``exact_fast`` (and a float32/float64 tensor on the CPU) the same floats, forward and backward, from nine
    shifted slices (:class:`_BoxMean3`); otherwise avg_pool2d itself."""
    if exact_fast and x.device.type == "cpu" and x.dtype in (torch.float32, torch.float64):
        return _BoxMean3.apply(x)
    return F.avg_pool2d(x, 3, 1)


class SSIMTarget:
    """What SSIM needs of the target alone (B, C, H, W): its reflect-padded copy (B, C, H + 2, W + 2), local mean
    and variance (B, C, H, W). A step compares one target with ten or more images; computing these once gives the
    same numbers bit for bit. A comparison with an SSIMTarget also takes the sliced mean filter
    (:func:`mean_filter3`, the same floats as avg_pool2d): the training step's fast path; ``ssim_distance`` with a
    plain tensor target computes everything with avg_pool2d, as before the speed work."""

    def __init__(self, y: torch.Tensor, fast_mean: bool = True):
        self.image = y
        self.fast_mean = fast_mean
        self.padded = F.pad(y, (1, 1, 1, 1), mode="reflect")
        self.mu = mean_filter3(self.padded, fast_mean)
        self.sigma = mean_filter3(self.padded * self.padded, fast_mean) - self.mu ** 2
        self.mu_sq = self.mu ** 2


def ssim_distance(x: torch.Tensor, y: torch.Tensor | SSIMTarget) -> torch.Tensor:
    """clamp((1 - SSIM) / 2, 0, 1) per pixel and channel (B, C, H, W): 3x3 mean filters on reflect-padded images
    (RNW's ``models/layers.py`` SSIM, as monodepth2). ``y`` may be an :class:`SSIMTarget` made once per target
    (then the mean filters are :func:`mean_filter3`'s sliced form, the same floats)."""
    t = y if isinstance(y, SSIMTarget) else SSIMTarget(y, fast_mean=False)
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    mu_x = mean_filter3(x, t.fast_mean)
    sigma_x = mean_filter3(x * x, t.fast_mean) - mu_x ** 2
    sigma_xy = mean_filter3(x * t.padded, t.fast_mean) - mu_x * t.mu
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
