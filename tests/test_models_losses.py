"""GAN losses, photometric error, smoothness and the depth mapping against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nightbench.models.depth_net import disp_to_depth
from nightbench.models.discriminator import ImagePool, PatchDiscriminator, coordinate_image, mean_normalise
from nightbench.models.losses import lsgan_d_loss, lsgan_g_loss, min_reprojection, photometric_error, smoothness


def test_lsgan_losses_hand_computed():
    real = torch.tensor([0.5, 1.5])
    fake = torch.tensor([0.2, -0.4])
    # L_D = 1/2 mean((0.5-1)^2, (1.5-1)^2) + 1/2 mean(0.2^2, 0.4^2) = 0.125 + 0.05
    assert float(lsgan_d_loss(real, fake)) == pytest.approx(0.175)
    # L_G = 1/2 mean((0.2-1)^2, (-0.4-1)^2) = 1/2 * (0.64 + 1.96) / 2
    assert float(lsgan_g_loss(fake)) == pytest.approx(0.65)
    assert float(lsgan_d_loss(torch.ones(3), torch.zeros(3))) == 0.0


def test_photometric_error_constant_images():
    a, b = torch.full((1, 3, 16, 16), 0.5), torch.full((1, 3, 16, 16), 0.3)
    assert float(photometric_error(a, a).abs().max()) < 1e-6
    c1 = 0.01 ** 2
    s = (2 * 0.5 * 0.3 + c1) / (0.5 ** 2 + 0.3 ** 2 + c1)  # SSIM of constant patches (variances 0)
    expected = 0.85 * (1 - s) / 2 + 0.15 * 0.2
    err = photometric_error(a, b)
    assert err.shape == (1, 1, 16, 16)
    assert float(err[0, 0, 4:-4, 4:-4].mean()) == pytest.approx(expected, rel=1e-4)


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


def test_discriminator_inputs_and_pool():
    depth = torch.rand(2, 1, 32, 64) * 10 + 1
    norm = mean_normalise(depth)
    np.testing.assert_allclose(norm.mean(dim=(2, 3)).numpy(), 1.0, rtol=1e-5)
    coords = coordinate_image(depth)
    assert coords.shape == (2, 2, 32, 64)
    assert float(coords[0, 0, 0, -1]) == 1.0 and float(coords[0, 1, -1, 0]) == 1.0 and float(coords.min()) == 0.0
    d = PatchDiscriminator(use_coords=True)
    assert d(depth).shape == (2, 1, 7, 15)
    assert PatchDiscriminator(use_coords=False)(depth).shape == (2, 1, 7, 15)
    # scale invariance from mu(.): scores do not change when the depth is scaled
    torch.testing.assert_close(d(depth), d(depth * 3.7), rtol=1e-4, atol=1e-5)
    pool = ImagePool(3, seed=0)
    for k in range(6):
        out = pool.query(torch.full((2, 1, 4, 4), float(k)))
        assert out.shape == (2, 1, 4, 4)
    assert len(pool.images) == 3
    clone = ImagePool(3)
    clone.load_state_dict(pool.state_dict())
    x = torch.full((2, 1, 4, 4), 9.0)
    torch.testing.assert_close(pool.query(x), clone.query(x))
