"""SBM: EWMA update (once per source frame and scale, as the released code), percentile statistic, mask share
responding to epsilon, combination with auto-mask."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nightbench.models.losses import min_reprojection
from nightbench.models.sbm import StatisticsBasedMask, batch_percentile, frame_difference


def test_ewma_update_hand_computed():
    sbm = StatisticsBasedMask(epsilon=10, beta=0.98)
    assert sbm.update(1.0) == pytest.approx(1.0)  # first observation initialises
    assert sbm.update(2.0) == pytest.approx(0.98 * 1.0 + 0.02 * 2.0)
    assert sbm.update(0.0) == pytest.approx(0.98 * 1.02)
    state = sbm.state_dict()
    other = StatisticsBasedMask(epsilon=99)
    other.load_state_dict(state)
    assert other.value == pytest.approx(0.98 * 1.02) and other.epsilon == 10


def test_observe_updates_once_per_source_in_order():
    a, b = torch.full((2, 1, 4, 4), 0.2), torch.full((2, 1, 4, 4), 0.6)
    sbm = StatisticsBasedMask(epsilon=10, beta=0.9)
    assert sbm.observe([a, b]) == pytest.approx(0.9 * 0.2 + 0.1 * 0.6)
    for _ in range(4):  # five scales of one iteration: ten updates
        sbm.observe([a, b])
    v = 0.2
    for x in [0.6] + [0.2, 0.6] * 4:
        v = 0.9 * v + 0.1 * x
    assert sbm.value == pytest.approx(v)


def test_frame_difference_and_batch_percentile_match_numpy():
    g = torch.Generator().manual_seed(0)
    t, s = torch.rand(3, 3, 20, 30, generator=g), torch.rand(3, 3, 20, 30, generator=g)
    d = frame_difference(t, s)
    np.testing.assert_allclose(d.numpy(), np.abs(t.numpy() - s.numpy()).mean(1, keepdims=True), atol=1e-6)
    expected = np.mean([np.percentile(d[i].numpy(), 20) for i in range(3)])
    assert float(batch_percentile(d, 20)) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("epsilon", [5, 10, 20, 40])
def test_mask_share_follows_epsilon(epsilon):
    g = torch.Generator().manual_seed(1)
    t, s = torch.rand(2, 3, 40, 50, generator=g), torch.rand(2, 3, 40, 50, generator=g)
    sbm = StatisticsBasedMask(epsilon)
    diffs = [frame_difference(t, s)]
    sbm.observe(diffs)
    removed = 1 - float(sbm.masks(diffs)[0].mean())
    assert removed == pytest.approx(epsilon / 100, abs=0.02)


def test_removed_pixels_drop_out_of_the_minimum():
    rep = [torch.full((1, 1, 2, 2), 0.3)]
    idt = [torch.full((1, 1, 2, 2), 0.5)]
    keep = [torch.tensor([[[[1.0, 0.0], [1.0, 1.0]]]])]
    loss, won = min_reprojection(rep, idt, keep)
    np.testing.assert_allclose(loss.numpy()[0, 0], [[0.3, 0.0], [0.3, 0.3]])
    np.testing.assert_array_equal(won.numpy()[0, 0], [[1, 0], [1, 1]])
    # auto-mask alone: identity wins where it is smaller
    loss, won = min_reprojection([torch.tensor([[[[0.3, 0.6]]]])], [torch.tensor([[[[0.5, 0.5]]]])])
    np.testing.assert_allclose(loss.numpy().ravel(), [0.3, 0.5])
    np.testing.assert_array_equal(won.numpy().ravel(), [1, 0])
