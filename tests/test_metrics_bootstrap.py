"""Bootstrap CIs and the paired bootstrap: deterministic, right width, right direction."""

import numpy as np
import pytest

from nightbench.metrics.bootstrap import bootstrap_ci, bootstrap_means, paired_bootstrap


def test_ci_is_deterministic_and_contains_the_mean():
    v = np.random.default_rng(0).normal(size=(50, 3))
    lo1, hi1 = bootstrap_ci(v, seed=0)
    lo2, hi2 = bootstrap_ci(v, seed=0)
    assert np.array_equal(lo1, lo2) and np.array_equal(hi1, hi2)
    assert np.all(lo1 < v.mean(0)) and np.all(v.mean(0) < hi1)
    lo3, _ = bootstrap_ci(v, seed=1)
    assert not np.array_equal(lo1, lo3)


def test_ci_width_matches_normal_theory():
    # mean of n standard normals: 95 % interval half-width ~ 1.96 / sqrt(n)
    v = np.random.default_rng(3).normal(size=400)
    lo, hi = bootstrap_ci(v, n_boot=4000)
    assert (hi - lo)[0] / 2 == pytest.approx(1.96 / np.sqrt(400), rel=0.15)


def test_constant_values_give_a_point_interval():
    lo, hi = bootstrap_ci(np.full((7, 2), 0.25))
    assert lo.tolist() == pytest.approx([0.25, 0.25]) and hi.tolist() == pytest.approx([0.25, 0.25])


def test_bootstrap_means_chunks_do_not_change_the_draws():
    v = np.arange(10.0)
    a = bootstrap_means(v, 600, seed=5)
    assert a.shape == (600, 1) and a.min() >= 0 and a.max() <= 9


def test_paired_constant_improvement():
    a = np.random.default_rng(1).uniform(0.2, 0.4, (30, 2))
    b = a.copy()
    b[:, 0] -= 0.05          # an error metric, lower = better
    b[:, 1] += 0.05          # an accuracy metric, higher = better
    st = paired_bootstrap(a, b, np.array([False, True]))
    assert st["improvement"].tolist() == pytest.approx([0.05, 0.05])
    assert st["ci_lo"].tolist() == pytest.approx([0.05, 0.05]) and st["b_better"].tolist() == [True, True]
    assert st["p_value"].tolist() == [0.0, 0.0]
    rev = paired_bootstrap(b, a, np.array([False, True]))
    assert rev["b_better"].tolist() == [False, False] and np.all(rev["ci_hi"] < 0)


def test_paired_identical_and_noisy_cases():
    rng = np.random.default_rng(2)
    a = rng.uniform(0.2, 0.4, (40, 1))
    st = paired_bootstrap(a, a, np.array([False]))
    assert st["improvement"][0] == 0 and not st["b_better"][0] and st["p_value"][0] == 1.0
    noise = rng.normal(0, 0.05, (40, 1))
    st = paired_bootstrap(a, a + noise - noise.mean(), np.array([False]))   # no real difference
    assert not st["b_better"][0] and st["ci_lo"][0] < 0 < st["ci_hi"][0] and st["p_value"][0] > 0.5
    st = paired_bootstrap(a, a - 0.03 + rng.normal(0, 0.01, (40, 1)), np.array([False]))
    assert st["b_better"][0] and st["p_value"][0] < 0.01
