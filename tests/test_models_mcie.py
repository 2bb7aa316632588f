"""MCIE: monotone mapping, clip limit honoured, one mapping for target and sources, numpy == torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nightbench.models.mcie import (
    apply_mapping,
    clipped_histogram_np,
    enhance_image,
    mcie_mapping,
    mcie_mapping_np,
)


def _dark_image(seed: int = 0, h: int = 48, w: int = 64) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.gamma(2.0, 8.0, (h, w, 3))  # dark, long-tailed like a night frame
    img[:10, :10] = 250  # a light spot
    return np.clip(img, 0, 255).astype(np.uint8)


def test_mapping_is_monotone_and_spans_the_range():
    gamma = mcie_mapping_np(_dark_image(), 0.008)
    assert gamma.shape == (3, 256)
    assert np.all(np.diff(gamma, axis=1) >= 0)
    assert gamma[:, 0] == pytest.approx(0.0) and gamma[:, -1] == pytest.approx(255.0)


def test_clip_limit_honoured_and_mass_preserved():
    img = _dark_image()
    sigma = 0.008
    n = img.shape[0] * img.shape[1]
    limit = sigma * n
    raw = np.bincount(img[..., 0].ravel(), minlength=256)
    assert raw.max() > limit  # the test image really has bins to clip
    excess = np.clip(raw - limit, 0, None).sum()
    hist = clipped_histogram_np(img[..., 0], sigma)
    assert hist.sum() == pytest.approx(n)
    assert hist.max() <= limit + excess / 256 + 1e-9
    # hand check of one clipped bin and one unclipped bin
    big, small = int(np.argmax(raw)), int(np.argmin(raw))
    assert hist[big] == pytest.approx(limit + excess / 256)
    assert hist[small] == pytest.approx(raw[small] + excess / 256)
    # the mapping's steps are bounded by the clipped bins: slope <= 255 * (limit + excess/256) / n
    gamma = mcie_mapping_np(img, sigma)
    cdf_range = np.cumsum(hist)[-1] - hist[0]
    assert np.diff(gamma[0]).max() <= 255 * (limit + excess / 256) / cdf_range + 1e-9


def test_hand_computed_two_level_image():
    # 4 pixels: three at level 0, one at level 255; sigma*N = 0.5*4 = 2 -> bin 0 clipped from 3 to 2,
    # excess 1 spread as 1/256 per bin; gamma(b) = (cdf(b) - cdf(0)) / (cdf(255) - cdf(0)) * 255.
    img = np.zeros((2, 2, 3), np.uint8)
    img[1, 1] = 255
    hist = np.full(256, 1 / 256)
    hist[0] += 2
    hist[255] += 1
    cdf = np.cumsum(hist)
    expected = (cdf - cdf[0]) / (cdf[-1] - cdf[0]) * 255
    np.testing.assert_allclose(mcie_mapping_np(img, 0.5)[0], expected)


def test_torch_mapping_equals_numpy_mapping():
    imgs = [_dark_image(s) for s in range(3)]
    batch = torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2).double() / 255
    gamma_t = mcie_mapping(batch, 0.004).numpy()
    for k, img in enumerate(imgs):
        np.testing.assert_allclose(gamma_t[k] * 255, mcie_mapping_np(img, 0.004), atol=1e-9)
        enhanced_t = apply_mapping(batch[k:k + 1], torch.from_numpy(gamma_t[k:k + 1]))[0]
        enhanced_np = enhance_image(img, 0.004)
        np.testing.assert_array_equal(np.round(enhanced_t.permute(1, 2, 0).numpy() * 255).astype(np.uint8),
                                      enhanced_np)


def test_same_mapping_for_target_and_sources():
    target = _dark_image(1)
    source = _dark_image(2)
    t = torch.from_numpy(np.stack([target])).permute(0, 3, 1, 2).float() / 255
    s = torch.from_numpy(np.stack([source])).permute(0, 3, 1, 2).float() / 255
    gamma = mcie_mapping(t, 0.008)
    out_t, out_s = apply_mapping(t, gamma), apply_mapping(s, gamma)
    # the source is mapped by the target's gamma, not by its own histogram
    np.testing.assert_allclose(out_s[0].permute(1, 2, 0).numpy() * 255,
                               enhance_image(source, 0.008, reference=target), atol=0.5 + 1e-4)
    assert not np.array_equal(enhance_image(source, 0.008, reference=target), enhance_image(source, 0.008))
    # equal input brightness -> equal output brightness across target and source (brightness consistency)
    same = (t == s)
    assert same.any()
    assert torch.equal(out_t[same], out_s[same])


def test_enhancement_brightens_a_dark_image():
    img = _dark_image()
    assert enhance_image(img, 0.008).mean() > 1.5 * img.mean()


def test_bad_input_is_rejected():
    with pytest.raises(ValueError):
        mcie_mapping_np(np.zeros((4, 4, 3), np.float32), 0.01)
