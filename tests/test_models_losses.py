"""GAN losses, photometric error, smoothness, the discriminator and the depth mapping against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support.nets import receptive_field
from torch import nn

from nightbench.models.depth_net import disp_to_depth
from nightbench.models.discriminator import (
    ImagePool,
    PatchDiscriminator,
    coordinate_image,
    discriminator_input,
    mean_normalise,
)
from nightbench.models.losses import (
    lsgan_d_loss,
    lsgan_g_loss,
    min_reprojection,
    photometric_error,
    smoothness,
    ssim_distance,
)


def test_lsgan_losses_hand_computed():
    """pix2pix GANLoss('lsgan'): plain mean squared error to 1 (real) and 0 (fake), no factor 1/2."""
    real = torch.tensor([0.5, 1.5])
    fake = torch.tensor([0.2, -0.4])
    # L_D = mean((0.5-1)^2, (1.5-1)^2) + mean(0.2^2, 0.4^2) = 0.25 + 0.1
    assert float(lsgan_d_loss(real, fake)) == pytest.approx(0.35)
    # L_G = mean((0.2-1)^2, (-0.4-1)^2) = (0.64 + 1.96) / 2
    assert float(lsgan_g_loss(fake)) == pytest.approx(1.3)
    assert float(lsgan_d_loss(torch.ones(3), torch.zeros(3))) == 0.0


def _ssim_distance_numpy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Reference for one (H, W) channel: 3x3 means over reflect-padded images, clamp((1 - SSIM) / 2, 0, 1)."""
    def mean3(a):
        p = np.pad(a, 1, mode="reflect")
        h, w = a.shape
        return sum(p[i:i + h, j:j + w] for i in range(3) for j in range(3)) / 9.0

    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mx, my = mean3(x), mean3(y)
    sx, sy, sxy = mean3(x * x) - mx ** 2, mean3(y * y) - my ** 2, mean3(x * y) - mx * my
    ssim = (2 * mx * my + c1) * (2 * sxy + c2) / ((mx ** 2 + my ** 2 + c1) * (sx + sy + c2))
    return np.clip((1 - ssim) / 2, 0, 1)


def test_photometric_error_hand_computed():
    """0.85 * SSIM distance (3x3 mean filters, reflect padding) + 0.15 * sqrt(d^2 + 1e-6), channel means."""
    a = torch.full((1, 3, 16, 16), 0.5, dtype=torch.float64)
    b = torch.full((1, 3, 16, 16), 0.3, dtype=torch.float64)
    torch.testing.assert_close(photometric_error(a, a), torch.full((1, 1, 16, 16), 0.15e-3, dtype=torch.float64))
    c1 = 0.01 ** 2
    s = (2 * 0.5 * 0.3 + c1) / (0.5 ** 2 + 0.3 ** 2 + c1)  # SSIM of constant patches (variances 0)
    expected = 0.85 * (1 - s) / 2 + 0.15 * np.sqrt(0.2 ** 2 + 1e-6)
    err = photometric_error(a, b)
    assert err.shape == (1, 1, 16, 16)
    np.testing.assert_allclose(err.numpy(), expected, rtol=1e-9)  # every pixel, the borders included
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(1, 2, 9, 11, generator=g, dtype=torch.float64), torch.rand(1, 2, 9, 11, generator=g,
                                                                                 dtype=torch.float64)
    ref = np.stack([_ssim_distance_numpy(x[0, c].numpy(), y[0, c].numpy()) for c in range(2)])
    np.testing.assert_allclose(ssim_distance(x, y)[0].numpy(), ref, rtol=1e-10, atol=1e-12)


def test_smoothness_hand_computed():
    disp = torch.ones(1, 1, 4, 4)
    img = torch.rand(1, 3, 4, 4)
    assert float(smoothness(disp, img)) == 0.0
    disp = torch.tensor([[[[1.0, 3.0], [1.0, 3.0]]]])  # mean 2 -> normalised [0.5, 1.5]
    img = torch.zeros(1, 3, 2, 2)  # flat image: weights exp(0) = 1
    # dx: |0.5 - 1.5| = 1 in both rows -> mean 1; dy: 0
    assert float(smoothness(disp, img)) == pytest.approx(1.0)
    img[..., 1] = 1.0  # an edge between the columns damps dx by exp(-1)
    assert float(smoothness(disp, img)) == pytest.approx(np.exp(-1))


def test_disp_to_depth_bounds():
    d = disp_to_depth(torch.tensor([0.0, 1.0, 0.5]))
    np.testing.assert_allclose(d.numpy(), [100.0, 0.1, 1 / (0.01 + 9.99 * 0.5)], rtol=1e-6)


def test_min_reprojection_without_automask():
    loss, won = min_reprojection([torch.tensor([[[[0.2]]]]), torch.tensor([[[[0.1]]]])], None)
    assert float(loss) == pytest.approx(0.1) and float(won) == 1.0


def test_discriminator_is_pix2pix_nlayer():
    """NLayerDiscriminator(n_layers=3) with InstanceNorm: 2,765,633 parameters, a 70-pixel receptive field."""
    d = PatchDiscriminator(use_coords=True)
    assert sum(p.numel() for p in d.parameters()) == 2_765_633
    convs = [m for m in d.net if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.stride[0], c.bias is not None) for c in convs] == [
        (3, 64, 2, True), (64, 128, 2, False), (128, 256, 2, False), (256, 512, 1, False), (512, 1, 1, True)]
    norms = [m for m in d.net if isinstance(m, nn.InstanceNorm2d)]
    assert len(norms) == 3 and all(n.affine for n in norms)
    assert receptive_field(d) == 70
    # the receptive field measured: one output unit of the convolution chain (all-positive weights, no
    # normalisation, which would couple every pixel) depends on exactly a 70x70 input window
    chain = nn.Sequential(*[nn.Conv2d(c.in_channels, c.out_channels, 4, c.stride, 1, bias=False) for c in convs])
    for c in chain:
        nn.init.constant_(c.weight, 1.0)
    x = torch.zeros(1, 3, 160, 160, dtype=torch.float64, requires_grad=True)
    y = chain.double()(x)
    y[0, 0, y.shape[2] // 2, y.shape[3] // 2].backward()
    rows, cols = np.nonzero(x.grad[0].abs().sum(0).numpy())
    assert (rows.max() - rows.min() + 1, cols.max() - cols.min() + 1) == (70, 70)
    assert PatchDiscriminator(use_coords=False).net[0].in_channels == 1


def test_discriminator_input_is_coordinates_and_normalised_disparity():
    disp = torch.rand(2, 1, 32, 64) * 0.5 + 0.01
    x = discriminator_input(disp)
    assert x.shape == (2, 3, 32, 64)
    np.testing.assert_allclose(x[0, 0, :, 5].numpy(), np.arange(32) / 31, rtol=1e-6)  # channel 0: y / (H - 1)
    np.testing.assert_allclose(x[1, 1, 7, :].numpy(), np.arange(64) / 63, rtol=1e-6)  # channel 1: x / (W - 1)
    np.testing.assert_allclose(x[:, 2].numpy(), (disp / disp.mean(dim=(2, 3), keepdim=True))[:, 0].numpy(),
                               rtol=1e-6)
    np.testing.assert_allclose(x[:, 2].mean(dim=(1, 2)).numpy(), 1.0, rtol=1e-5)
    torch.testing.assert_close(discriminator_input(disp, use_coords=False), x[:, 2:])
    torch.testing.assert_close(mean_normalise(disp), x[:, 2:])
    torch.testing.assert_close(coordinate_image(disp), x[:, :2])


def test_discriminator_scores_and_pool():
    disp = torch.rand(2, 1, 64, 64) * 0.5 + 0.01
    d = PatchDiscriminator(use_coords=True)
    assert d(disp).shape == (2, 1, 6, 6)
    # scale invariance from the mean normalisation: scores do not change when the disparity is scaled
    torch.testing.assert_close(d(disp), d(disp * 3.7), rtol=1e-4, atol=1e-5)
    # instance normalisation: a map's score does not depend on the other maps of the batch
    torch.testing.assert_close(d(disp)[:1], d(disp[:1]), rtol=1e-5, atol=1e-6)
    pool = ImagePool(3, seed=0)
    for k in range(6):
        out = pool.query(torch.full((2, 1, 4, 4), float(k)))
        assert out.shape == (2, 1, 4, 4)
    assert len(pool.images) == 3
    clone = ImagePool(3)
    clone.load_state_dict(pool.state_dict())
    x = torch.full((2, 1, 4, 4), 9.0)
    torch.testing.assert_close(pool.query(x), clone.query(x))
