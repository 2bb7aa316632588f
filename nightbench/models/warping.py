"""View synthesis as RNW's released code does it (``models/layers.py`` Backproject/Project, ``models/rnw.py``
generate_images_pred): back-project every target pixel (integer coordinates) with its depth, move it into the
source camera, project, normalise by (W - 1, H - 1) to [-1, 1], then ``grid_sample`` (bilinear,
``padding_mode='border'``, ``align_corners=False``).

That last pair is monodepth2's convention, kept for fidelity: with ``align_corners=False`` grid value -1 is the
left edge of pixel 0, so a point that projects to pixel x is sampled at x * W / (W - 1) - 1/2 (the same in y).
Points that leave the source image take the nearest border pixel instead of 0.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

EPS = 1e-7


def source_coordinates(depth_target: torch.Tensor, T_source_target: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Pixel coordinates (B, H, W, 2) as (x, y) where each target pixel lands in the source image.

    depth_target (B, 1, H, W) metres; T_source_target (B, 4, 4) maps target-camera points into the source camera;
    K (B, 3, 3) intrinsics at this resolution (pixel centres at integer coordinates)."""
    b, _, h, w = depth_target.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=depth_target.dtype, device=depth_target.device),
                            torch.arange(w, dtype=depth_target.dtype, device=depth_target.device), indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones_like(xs).reshape(-1)])  # (3, HW)
    points_target = torch.linalg.inv(K) @ pix * depth_target.reshape(b, 1, -1)  # (B, 3, HW)
    P = K @ T_source_target[:, :3, :]  # (B, 3, 4)
    cam = P[:, :, :3] @ points_target + P[:, :, 3:]
    xy = cam[:, :2] / (cam[:, 2:3] + EPS)
    return xy.reshape(b, 2, h, w).permute(0, 2, 3, 1)


def warp_source(source: torch.Tensor, depth_target: torch.Tensor, T_source_target: torch.Tensor,
                K: torch.Tensor) -> torch.Tensor:
    """Sample ``source`` (B, C, H, W) where target pixels land in the source view -> reconstructed target
    (B, C, H, W). Arguments as :func:`source_coordinates`."""
    _, _, h, w = source.shape
    xy = source_coordinates(depth_target, T_source_target, K)
    grid = torch.stack([xy[..., 0] / (w - 1), xy[..., 1] / (h - 1)], -1) * 2 - 1
    return F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=False)
