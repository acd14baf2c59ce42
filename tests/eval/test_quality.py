"""Reward-quality metrics against hand-computed values."""

import numpy as np
import pytest

from rmtl.eval import quality as q


def test_spearman_monotone_reversed_constant():
    x = np.arange(6.0)
    assert q.spearman(x, x**3) == pytest.approx(1.0)
    assert q.spearman(x, -np.exp(x)) == pytest.approx(-1.0)
    assert q.spearman(np.full(6, 0.95), x) == 0.0  # constant: defined, not NaN
    assert q.spearman(x, np.zeros(6)) == 0.0


def test_spearman_with_ties_by_hand():
    # x ranks 1 2 3 4; y = [1, 2, 2, 3] ranks 1, 2.5, 2.5, 4
    # pearson of (1,2,3,4) and (1,2.5,2.5,4): dx = -1.5 -.5 .5 1.5, dy = -1.5 0 0 1.5
    # sum dx dy = 4.5, |dx|^2 = 5, |dy|^2 = 4.5 -> 4.5 / sqrt(22.5)
    assert q.spearman([1, 2, 3, 4], [1, 2, 2, 3]) == pytest.approx(4.5 / np.sqrt(22.5))
    assert q.rankdata([3.0, 1.0, 3.0, 2.0]).tolist() == [3.5, 1.0, 3.5, 2.0]


def test_voc_per_segment():
    phases = np.array([0, 0, 0, 0, 1, 1, 2, 2, 2])
    progress = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.1, 0.2, 0.3])
    score = np.array([1, 2, 3, 4, 9, 9, 3, 2, 1.0])
    # the 2-step align stretch is too short to order; approach monotone; grasp reversed
    assert q.voc_segments(score, progress, phases) == [(0, 1.0), (2, -1.0)]
    assert q.voc_segments(score, progress, phases, min_len=2)[1] == (1, 0.0)  # constant score
    assert q.segments([2, 2, 0]) == [(2, 0, 2), (0, 2, 3)]


def test_auroc_by_hand():
    assert q.auroc([3, 4], [1, 2]) == 1.0
    assert q.auroc([1, 2], [3, 4]) == 0.0
    # pairs: (2 vs 1) win, (2 vs 2) tie, (0 vs 1) loss, (0 vs 2) loss -> 1.5 / 4
    assert q.auroc([2, 0], [1, 2]) == pytest.approx(0.375)
    assert np.isnan(q.auroc([], [1.0]))


def test_pairwise_clipped_and_switches():
    assert q.pairwise_win([1, 2, 3], [0, 2, 4]) == pytest.approx(0.5)
    assert q.clipped_fraction([0.0, -1.0, -0.5, -0.2]) == 0.5
    r = np.array([-0.9, -0.8, -0.5, -0.6, -0.2])
    ph = np.array([0, 0, 1, 0, 2])  # forward switches at t=2 (0->1) only; 1->0 and 0->2 are not
    np.testing.assert_allclose(q.switch_deltas(r, ph), [0.3])


def test_bootstrap_ratio_is_pooled_mean_with_interval():
    num, den = [1.0, 3.0, 2.0], [1, 2, 1]  # pooled mean 6 / 4
    out = q.bootstrap_ratio(num, den, n_boot=500, seed=1)
    assert out["mean"] == pytest.approx(1.5) and out["n"] == 3
    assert out["lo"] <= 1.5 <= out["hi"]
    assert q.bootstrap_ratio([], [])["mean"] is None
    assert q.bootstrap_ratio([0.7], [1])["lo"] is None  # one group: no interval
    # deterministic for a seed
    assert out == q.bootstrap_ratio(num, den, n_boot=500, seed=1)


def test_bootstrap_ci_generic():
    groups = [[1.0], [2.0], [3.0], [4.0]]
    out = q.bootstrap_ci(groups, lambda gs: float(np.mean([g[0] for g in gs])), n_boot=300)
    assert out["mean"] == 2.5 and 1.0 <= out["lo"] <= 2.5 <= out["hi"] <= 4.0


def test_t_quantiles_match_the_table():
    from rmtl.eval.quality import t_quantile

    for df, want in [(4, 2.776), (9, 2.262), (19, 2.093), (39, 2.023), (1000, 1.962)]:
        assert abs(t_quantile(0.975, df) - want) < 2e-3
    assert abs(t_quantile(0.025, 19) + 2.093) < 2e-3


def test_bootstrap_ratio_counts_the_resamples_it_drops():
    import numpy as np

    from rmtl.eval.quality import bootstrap_ratio

    num, den = np.array([0.5, 0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0])
    r = bootstrap_ratio(num, den, n_boot=500, seed=3)
    rng = np.random.default_rng(3)
    idx = rng.integers(0, 4, (500, 4))
    assert r["dropped"] == int((den[idx].sum(1) == 0).sum()) > 0
    assert r["mean"] == 0.5 and r["lo"] == r["hi"] == 0.5  # every defined resample is 0.5


def test_expanded_bca_covers_where_the_percentile_interval_does_not():
    """20 episodes of a skewed statistic (bench/intervals.py's population): the percentile
    interval under-covers; the expanded BCa is close to 95%."""
    import numpy as np

    from rmtl.eval.quality import bootstrap_ratio

    rng = np.random.default_rng(7)
    truth = 2 * 4.0 / 5.5 - 1
    hits = {"percentile": 0, "bca": 0}
    trials = 300
    for t in range(trials):
        m = 1 + rng.poisson(0.8, 20)
        num = np.array([np.sum(2 * rng.beta(4.0, 1.5, k) - 1) for k in m])
        for method in hits:
            r = bootstrap_ratio(num, m.astype(float), 400, seed=t, method=method)
            hits[method] += r["lo"] <= truth <= r["hi"]
    cov = {k: v / trials for k, v in hits.items()}
    assert cov["bca"] >= 0.925 and cov["bca"] > cov["percentile"] + 0.01, cov
