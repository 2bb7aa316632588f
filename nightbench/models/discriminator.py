"""PBR's discriminator (pix2pix ``NLayerDiscriminator(n_layers=3)``, RNW's ``models/gan.py``), its input
(image coordinates and mean-normalised disparity, as ``models/rnw.py`` builds it) and the image pool."""

from __future__ import annotations

import torch
from torch import nn


class PatchDiscriminator(nn.Module):
    """Five 4x4 convolutions with padding 1 -> a patch map of real/fake scores (LSGAN, no sigmoid).

    in->64 (stride 2, bias) + LeakyReLU(0.2); 64->128, 128->256 (stride 2) and 256->512 (stride 1), each without
    bias, InstanceNorm2d with affine parameters and LeakyReLU(0.2); 512->1 (stride 1, bias). Receptive field 70
    pixels; 2,765,633 parameters with the 3-channel input. Instance normalisation is per map, so real and pooled
    fake maps can share one forward call (one DDP pass).
    Input: disparity (B, 1, H, W) (the sigmoid output at scale 0); the network sees cat(y, x, disp / mean(disp))
    with ``use_coords`` (RNW's ``use_position_map``), else disp / mean(disp) alone.
    """

    def __init__(self, use_coords: bool = True, ndf: int = 64, n_layers: int = 3):
        super().__init__()
        self.use_coords = use_coords
        # the training step's fast path (reference_step: false) may take the discriminator step's scores of this
        # step's own fake maps from L_G's forward of them (train/loop.py); False forwards them again
        self.reuse_fake_forward = True
        layers: list[nn.Module] = [nn.Conv2d(3 if use_coords else 1, ndf, 4, 2, 1), nn.LeakyReLU(0.2, True)]
        mult = 1
        for n in range(1, n_layers + 1):
            prev, mult = mult, min(2 ** n, 8)
            stride = 2 if n < n_layers else 1
            layers += [nn.Conv2d(ndf * prev, ndf * mult, 4, stride, 1, bias=False),
                       nn.InstanceNorm2d(ndf * mult, affine=True), nn.LeakyReLU(0.2, True)]
        layers.append(nn.Conv2d(ndf * mult, 1, 4, 1, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, disp: torch.Tensor) -> torch.Tensor:
        return self.net(discriminator_input(disp, self.use_coords))


def mean_normalise(disp: torch.Tensor) -> torch.Tensor:
    """mu(d) = d / avg(d), the average over each map's spatial dimensions (B, 1, H, W); removes the scale."""
    return disp / disp.mean(dim=(2, 3), keepdim=True)


def coordinate_image(like: torch.Tensor) -> torch.Tensor:
    """I_p: (B, 2, H, W) with channel 0 = y / (H-1), channel 1 = x / (W-1), both in [0, 1] (RNW's height_map,
    width_map, in that order)."""
    b, _, h, w = like.shape
    ys = torch.arange(h, dtype=like.dtype, device=like.device) / (h - 1)
    xs = torch.arange(w, dtype=like.dtype, device=like.device) / (w - 1)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gy, gx]).unsqueeze(0).expand(b, 2, h, w)


def discriminator_input(disp: torch.Tensor, use_coords: bool = True) -> torch.Tensor:
    """(B, 1, H, W) disparity -> (B, 3, H, W) cat(y, x, mu(disp)), or (B, 1, H, W) mu(disp)."""
    x = mean_normalise(disp)
    return torch.cat([coordinate_image(disp), x], 1) if use_coords else x


class ImagePool:
    """Pool of the last ``size`` generated maps (pix2pix): each query returns, per map, either the new map or
    (with probability 1/2, once the pool is full) a stored one that the new map replaces. Own RNG, saved in
    checkpoints so that resumed runs draw the same."""

    def __init__(self, size: int = 50, seed: int = 0):
        self.size = size
        self.images: list[torch.Tensor] = []
        self.generator = torch.Generator().manual_seed(seed)

    def query(self, maps: torch.Tensor) -> torch.Tensor:
        """(B, ...) new maps -> (B, ...) the maps the discriminator step sees (detached), the pool updated."""
        return self.query_sources(maps)[0]

    def query_sources(self, maps: torch.Tensor) -> tuple[torch.Tensor, list[bool]]:
        """:meth:`query`, and per returned map whether it is the new map itself (True) or a stored one (False).
        The same random draws as :meth:`query`: the two return the same maps and leave the same pool."""
        if self.size <= 0:
            return maps, [True] * maps.shape[0]
        out, own = [], []
        for m in maps.detach():
            m = m.unsqueeze(0)
            if len(self.images) < self.size:
                self.images.append(m.cpu().clone())
                out.append(m)
                own.append(True)
            elif torch.rand(1, generator=self.generator).item() > 0.5:
                i = int(torch.randint(0, self.size, (1,), generator=self.generator).item())
                old = self.images[i].to(m.device)
                self.images[i] = m.cpu().clone()
                out.append(old)
                own.append(False)
            else:
                out.append(m)
                own.append(True)
        return torch.cat(out, 0), own

    def state_dict(self) -> dict:
        return {"size": self.size, "images": [t.clone() for t in self.images],
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.size = int(state["size"])
        self.images = [t.clone() for t in state["images"]]
        self.generator.set_state(state["generator"])
