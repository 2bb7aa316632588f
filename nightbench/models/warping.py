"""View synthesis: reconstruct the target frame from a source frame through target depth and relative pose.

Pixel centres are at integer coordinates (kornia's ``warp_frame_depth``, ``align_corners=True``), matching the
intrinsics convention of nightbench datasets (a horizontal flip maps cx to W - 1 - cx).
"""

from __future__ import annotations

import torch
from kornia.geometry.depth import warp_frame_depth


def warp_source(source: torch.Tensor, depth_target: torch.Tensor, T_source_target: torch.Tensor,
                K: torch.Tensor) -> torch.Tensor:
    """Sample ``source`` (B, C, H, W) where target pixels land in the source view.

    depth_target (B, 1, H, W) metres; T_source_target (B, 4, 4) maps target-camera points into the source
    camera; K (B, 3, 3) intrinsics at this resolution. Returns the reconstructed target (B, C, H, W); pixels
    that project outside the source are 0.
    """
    return warp_frame_depth(source, depth_target, T_source_target, K)

