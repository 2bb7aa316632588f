"""PBR's PatchGAN discriminator, the coordinate image I_p, mean normalisation mu(D) and the image pool."""

from __future__ import annotations

import torch
from torch import nn


class PatchDiscriminator(nn.Module):
    """Three 4x4 convolutions (stride 2, 2, 1) -> a patch map of real/fake scores (LSGAN, no sigmoid).

    No batch normalisation: real and fake maps go through one forward call (one DDP pass) without mixing
    statistics. Input: (B, 1 + 2, H, W) = mu(depth) concatenated with I_p, or (B, 1, H, W) when ``use_coords`` is False.
    """

    def __init__(self, use_coords: bool = True, ndf: int = 64):
        super().__init__()
        self.use_coords = use_coords
        cin = 3 if use_coords else 1
        self.net = nn.Sequential(
            nn.Conv2d(cin, ndf, 4, 2, 1), nn.LeakyReLU(0.2, inplace=True),
            nn.Conv2d(ndf, ndf * 2, 4, 2, 1), nn.LeakyReLU(0.2, inplace=True),
            nn.Conv2d(ndf * 2, 1, 4, 1, 1))

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        x = mean_normalise(depth)
        if self.use_coords:
            x = torch.cat([coordinate_image(depth), x], 1)
        return self.net(x)


def mean_normalise(depth: torch.Tensor) -> torch.Tensor:
    """mu(D) = D / avg(D), the average taken over each map's spatial dimensions. (B, 1, H, W)."""
    return depth / depth.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)


def coordinate_image(like: torch.Tensor) -> torch.Tensor:
    """I_p: (B, 2, H, W) with channel 0 = x / (W-1), channel 1 = y / (H-1), both in [0, 1]."""
    b, _, h, w = like.shape
    ys = torch.linspace(0, 1, h, dtype=like.dtype, device=like.device)
    xs = torch.linspace(0, 1, w, dtype=like.dtype, device=like.device)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx, gy]).unsqueeze(0).expand(b, 2, h, w)


class ImagePool:
    """Pool of the last ``size`` generated maps (pix2pix): each query returns, per map, either the new map or
    (with probability 1/2, once the pool is full) a stored one that the new map replaces. Own RNG, saved in
    checkpoints so that resumed runs draw the same."""

    def __init__(self, size: int = 50, seed: int = 0):
        self.size = size
        self.images: list[torch.Tensor] = []
        self.generator = torch.Generator().manual_seed(seed)

    def query(self, maps: torch.Tensor) -> torch.Tensor:
        if self.size <= 0:
            return maps
        out = []
        for m in maps.detach():
            m = m.unsqueeze(0)
            if len(self.images) < self.size:
                self.images.append(m.cpu().clone())
                out.append(m)
            elif torch.rand(1, generator=self.generator).item() > 0.5:
                i = int(torch.randint(0, self.size, (1,), generator=self.generator).item())
                old = self.images[i].to(m.device)
                self.images[i] = m.cpu().clone()
                out.append(old)
            else:
                out.append(m)
        return torch.cat(out, 0)

    def state_dict(self) -> dict:
        return {"size": self.size, "images": [t.clone() for t in self.images],
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.size = int(state["size"])
        self.images = [t.clone() for t in state["images"]]
        self.generator.set_state(state["generator"])
