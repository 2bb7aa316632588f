"""MCIE as RNW's released ``transforms/cv2_transforms.py`` EqualizeHist: integer histogram, clip limit int(N sigma),
round(excess / 256) added per bin, the CDF minimum over non-zero bins, the result truncated to uint8; hand-computed
small images for each integer step; one mapping for target and sources; numpy == torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nightbench.models.mcie import (
    apply_mapping,
    clipped_histogram_np,
    enhance_image,
    mapping_levels,
    mcie_mapping,
    mcie_mapping_np,
)


def _dark_image(seed: int = 0, h: int = 48, w: int = 64) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.gamma(2.0, 8.0, (h, w, 3))  # dark, long-tailed like a night frame
    img[:10, :10] = 250  # a light spot
    return np.clip(img, 0, 255).astype(np.uint8)


def _levels(counts: dict[int, int], shape: tuple[int, int]) -> np.ndarray:
    """A (H, W, 3) uint8 image with counts[level] pixels of each level (all three channels alike)."""
    flat = np.concatenate([np.full(n, v, np.uint8) for v, n in counts.items()])
    assert flat.size == shape[0] * shape[1]
    return np.repeat(flat.reshape(shape)[..., None], 3, axis=2)


def test_mapping_is_monotone_integer_and_spans_the_range():
    gamma = mcie_mapping_np(_dark_image(), 0.008)
    assert gamma.shape == (3, 256) and gamma.dtype == np.uint8
    assert np.all(np.diff(gamma.astype(int), axis=1) >= 0)
    assert list(gamma[:, 0]) == [0, 0, 0] and list(gamma[:, -1]) == [255, 255, 255]


def test_clip_limit_is_floored_and_excess_rounded_per_bin():
    img = _dark_image()
    sigma = 0.008
    n = img.shape[0] * img.shape[1]  # 3072 pixels: sigma * N = 24.576 -> limit 24
    raw = np.bincount(img[..., 0].ravel(), minlength=256)
    assert raw.max() > 24
    excess = int(np.clip(raw - 24, 0, None).sum())
    hist = clipped_histogram_np(img[..., 0], sigma)
    assert hist.dtype == np.int64
    add = int(np.round(excess / 256))
    big, small = int(np.argmax(raw)), int(np.argmin(raw))
    assert hist[big] == 24 + add and hist[small] == raw[small] + add
    assert hist.sum() == n - excess + 256 * add


def test_hand_computed_floor_of_the_limit_and_masked_zero_bins():
    # 100 pixels: 60 at level 10, 30 at 20, 10 at 200; sigma 0.337: limit int(33.7) = 33, so bin 10 keeps 33
    # (excess 27, round(27 / 256) = 0 added). cdf: 0 for bins 0..9 (masked -> 0), 33 for 10..19, 63 for
    # 20..199, 73 from 200. gamma = (cdf - 33) * 255 / 40: 0, trunc(191.25) = 191, 255.
    img = _levels({10: 60, 20: 30, 200: 10}, (10, 10))
    hist = clipped_histogram_np(img[..., 0], 0.337)
    assert (hist[10], hist[20], hist[200], hist.sum()) == (33, 30, 10, 73)
    expected = np.zeros(256, np.uint8)
    expected[20:200], expected[200:] = 191, 255
    np.testing.assert_array_equal(mcie_mapping_np(img, 0.337)[0], expected)


def test_hand_computed_half_to_even_rounding_and_truncation():
    # 1024 pixels: 700 at level 100, 54 at each of 0, 50, 150, 200, 250, 255; sigma 0.0595: limit int(60.928) = 60,
    # excess 640, 640 / 256 = 2.5 -> 2 (halves to even) added to every bin. cdf(0) = 56 (the minimum), cdf(255) =
    # 6 * 56 + 62 + 249 * 2 = 896, span 840. gamma(49) = (154 - 56) * 255 / 840 = 29.75 -> 29; gamma(50) =
    # (210 - 56) * 255 / 840 = 46.75 -> 46; gamma(100) = (370 - 56) * 255 / 840 = 95.32 -> 95; gamma(254) = 238.
    img = _levels({100: 700, 0: 54, 50: 54, 150: 54, 200: 54, 250: 54, 255: 54}, (32, 32))
    hist = clipped_histogram_np(img[..., 0], 0.0595)
    assert (hist[100], hist[0], hist[1], hist.sum()) == (62, 56, 2, 896)
    gamma = mcie_mapping_np(img, 0.0595)[0]
    assert [gamma[b] for b in (0, 49, 50, 100, 254, 255)] == [0, 29, 46, 95, 238, 255]


def test_hand_computed_constant_channel_maps_to_zero():
    # 16 pixels at level 100, sigma 0.5: limit 8, excess 8, round(8 / 256) = 0: the non-zero cdf is constant (8),
    # so the masked division leaves every bin masked and the mapping is 0 everywhere.
    img = np.full((4, 4, 3), 100, np.uint8)
    np.testing.assert_array_equal(mcie_mapping_np(img, 0.5), np.zeros((3, 256), np.uint8))
    np.testing.assert_array_equal(mapping_levels(torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255, 0.5),
                                  np.zeros((1, 3, 256)))


def test_torch_mapping_equals_numpy_mapping():
    imgs = [_dark_image(s) for s in range(3)] + [_levels({100: 700, 0: 54, 50: 54, 150: 54, 200: 54, 250: 54,
                                                          255: 54}, (32, 32))[:24, :32]]
    for sigma in (0.004, 0.008, 0.0595):
        for img in imgs:
            batch = torch.from_numpy(img[None]).permute(0, 3, 1, 2).float() / 255
            np.testing.assert_array_equal(mapping_levels(batch, sigma)[0].numpy(), mcie_mapping_np(img, sigma))
            gamma = mcie_mapping(batch, sigma)
            enhanced_t = apply_mapping(batch, gamma)[0]
            # ToTensor of the released uint8 result: exactly level / 255 in float32
            expected = torch.from_numpy(enhance_image(img, sigma)).permute(2, 0, 1).float() / 255
            assert torch.equal(enhanced_t, expected)


def test_same_mapping_for_target_and_sources():
    target = _dark_image(1)
    source = _dark_image(2)
    t = torch.from_numpy(np.stack([target])).permute(0, 3, 1, 2).float() / 255
    s = torch.from_numpy(np.stack([source])).permute(0, 3, 1, 2).float() / 255
    gamma = mcie_mapping(t, 0.008)
    out_t, out_s = apply_mapping(t, gamma), apply_mapping(s, gamma)
    # the source is mapped by the target's gamma, not by its own histogram
    np.testing.assert_array_equal(np.round(out_s[0].permute(1, 2, 0).numpy() * 255).astype(np.uint8),
                                  enhance_image(source, 0.008, reference=target))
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
