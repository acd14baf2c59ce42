"""Reward-quality metrics: pure functions on per-step sequences (``docs/reward_report.md``).

* :func:`spearman` -- rank correlation with average ranks for ties; 0.0 (not NaN) when either
  side is constant, since a flat reward orders nothing.
* :func:`voc_segments` -- value-order correlation (GVL's VOC): Spearman of a score with
  privileged progress over each contiguous stretch where one micro-task is active.
* :func:`auroc` -- probability that a positive scores above a negative (ties count half).
* :func:`pairwise_win` -- the same for paired values: share of pairs where ``a > b``.
* :func:`clipped_fraction` -- share of shaped steps sitting at 0 or -1.
* :func:`switch_deltas` -- the change of a reward on the steps where the active micro-task moves on.
* :func:`bootstrap_ci`, :func:`bootstrap_ratio` -- BCa intervals of a statistic over resampled
  episodes (:func:`bca_interval`), with the count of resamples where it was undefined.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from statistics import NormalDist

import numpy as np


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n with ties given their average rank."""
    x = np.asarray(x, dtype=np.float64)
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    start = np.cumsum(counts) - counts  # 0-based rank of each distinct value's first copy
    return (start + (counts + 1) / 2.0)[inverse]


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation; 0.0 when either side is constant (or has fewer than 2 items)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(x) < 2:
        return 0.0
    dx, dy = x - x.mean(), y - y.mean()
    den = np.sqrt((dx * dx).sum() * (dy * dy).sum())
    if den <= 1e-300:
        return 0.0
    return float(np.clip((dx * dy).sum() / den, -1.0, 1.0))


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho; 0.0 when either sequence is constant."""
    if len(x) != len(y):
        raise ValueError(f"length mismatch: {len(x)} vs {len(y)}")
    return pearson(rankdata(x), rankdata(y))


def segments(phases: np.ndarray) -> list[tuple[int, int, int]]:
    """Contiguous runs of one value: ``(phase, start, stop)`` with ``stop`` exclusive."""
    phases = np.asarray(phases)
    out, start = [], 0
    for t in range(1, len(phases) + 1):
        if t == len(phases) or phases[t] != phases[start]:
            out.append((int(phases[start]), start, t))
            start = t
    return out


def voc_segments(
    score: np.ndarray, progress: np.ndarray, phases: np.ndarray, min_len: int = 3
) -> list[tuple[int, float]]:
    """``(micro-task, rho)`` for every stretch of at least ``min_len`` steps of one micro-task.

    Args:
        score: ``(T,)`` the active prompt's score at each step.
        progress: ``(T,)`` privileged progress of the active micro-task at each step.
        phases: ``(T,)`` active micro-task at each step.
        min_len: Shorter stretches order too few points to count.
    """
    score, progress = np.asarray(score), np.asarray(progress)
    return [
        (k, spearman(score[a:b], progress[a:b])) for k, a, b in segments(phases) if b - a >= min_len
    ]


def auroc(pos: Sequence[float], neg: Sequence[float]) -> float:
    """P(positive > negative) + 0.5 P(tie); NaN if either side is empty."""
    pos, neg = np.asarray(pos, dtype=np.float64), np.asarray(neg, dtype=np.float64)
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    r = rankdata(np.concatenate([pos, neg]))
    u = r[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2.0
    return float(u / (len(pos) * len(neg)))


def pairwise_win(a: Sequence[float], b: Sequence[float]) -> float:
    """Share of pairs ``(a_i, b_i)`` with ``a_i > b_i`` (ties count half); NaN if empty."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) != len(b):
        raise ValueError("pairwise_win needs paired sequences of one length")
    if len(a) == 0:
        return float("nan")
    return float(np.mean((a > b) + 0.5 * (a == b)))


def clipped_fraction(shaped: np.ndarray, lo: float = -1.0, hi: float = 0.0) -> float:
    """Share of steps at the output's bounds (no signal passes a clipped step)."""
    s = np.asarray(shaped, dtype=np.float64)
    if len(s) == 0:
        return float("nan")
    return float(np.mean((s <= lo) | (s >= hi)))


def switch_deltas(reward: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """``reward[t] - reward[t-1]`` at every step ``t`` where the micro-task moves on (k -> k+1)."""
    reward, phases = np.asarray(reward, dtype=np.float64), np.asarray(phases)
    t = np.flatnonzero(phases[1:] == phases[:-1] + 1) + 1
    return reward[t] - reward[t - 1]


def t_quantile(p: float, df: float) -> float:
    """Student-t quantile (Cornish-Fisher series in 1/df; |error| < 1e-3 for df >= 4)."""
    z = NormalDist().inv_cdf(p)
    v = float(df)
    return (
        z
        + (z**3 + z) / (4 * v)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3)
        + (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / (92160 * v**4)
    )


def bca_interval(
    boot: np.ndarray, point: float, jack: np.ndarray, level: float = 0.95, n: int | None = None
) -> tuple[float, float] | None:
    """The bias-corrected and accelerated (BCa) bootstrap interval (Efron 1987), expanded for
    small samples (Hesterberg 2015).

    Args:
        boot: The statistic on each (valid) bootstrap resample.
        point: The statistic on the data.
        jack: The statistic with each group left out in turn (NaN where undefined).
        level: Coverage.
        n: Number of groups; with it the normal quantiles become
            ``sqrt(n / (n - 1)) * t_{n-1}`` ones ("expanded"), which undoes the bootstrap's
            narrowness at small n (its variance is the plug-in one, divided by n, not n - 1).

    Percentile intervals under-cover at the small episode counts a reward report uses (measured
    with ``bench/intervals.py``: ~0.90 at 20 episodes); BCa corrects the statistic's bias (z0)
    and skew (acceleration a), the expansion its small-sample spread.
    """
    boot = np.asarray(boot, dtype=np.float64)
    if len(boot) == 0:
        return None
    if np.all(boot == boot[0]):
        return float(boot[0]), float(boot[0])
    nd = NormalDist()
    B = len(boot)
    below = (np.sum(boot < point) + 0.5 * np.sum(boot == point)) / B
    z0 = nd.inv_cdf(min(max(below, 0.5 / B), 1.0 - 0.5 / B))
    jack = np.asarray(jack, dtype=np.float64)
    jack = jack[np.isfinite(jack)]
    acc = 0.0
    if len(jack) >= 3:
        d = jack.mean() - jack
        den = 6.0 * np.sum(d * d) ** 1.5
        acc = float(np.sum(d**3) / den) if den > 0 else 0.0
    a = (1.0 - level) / 2.0
    if n is not None and n >= 3:
        scale = float(np.sqrt(n / (n - 1)))
        zs = (scale * t_quantile(a, n - 1), scale * t_quantile(1.0 - a, n - 1))
    else:
        zs = (nd.inv_cdf(a), nd.inv_cdf(1.0 - a))
    qs = []
    for z in zs:
        w = z0 + z
        qs.append(nd.cdf(z0 + w / (1.0 - acc * w)))
    lo, hi = np.quantile(boot, qs)
    return float(lo), float(hi)


def bootstrap_ci(
    groups: Sequence,
    stat: Callable[[list], float],
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[str, float | None]:
    """The statistic on all groups (episodes) and a BCa bootstrap interval over them.

    Args:
        groups: One item per episode (or episode pair); resampled with replacement.
        stat: Maps a list of groups to a number (NaN where undefined).
        n_boot: Resamples.
        seed: RNG seed (the report is reproducible).
        level: Interval coverage.

    Returns:
        ``{"mean", "lo", "hi", "n", "dropped"}``: values are None where undefined; ``dropped``
        counts the resamples on which the statistic was undefined (left out of the interval).
    """
    groups = list(groups)
    point = stat(groups) if groups else float("nan")
    out: dict[str, float | None] = {"mean": _finite(point), "lo": None, "hi": None}
    out["n"] = len(groups)
    out["dropped"] = 0
    if len(groups) < 2 or not np.isfinite(point) or n_boot <= 0:
        return out
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(n_boot):
        idx = rng.integers(0, len(groups), len(groups))
        v = stat([groups[i] for i in idx])
        if np.isfinite(v):
            vals.append(v)
    out["dropped"] = n_boot - len(vals)
    jack = np.array([stat(groups[:i] + groups[i + 1 :]) for i in range(len(groups))], float)
    ci = bca_interval(np.array(vals), float(point), jack, level, n=len(groups))
    if ci is not None:
        out["lo"], out["hi"] = ci
    return out


def bootstrap_ratio(
    num: Sequence[float],
    den: Sequence[float],
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
    method: str = "bca",
) -> dict[str, float | None]:
    """``sum(num) / sum(den)`` over groups, with a vectorised BCa bootstrap over groups.

    The mean of per-stretch values pooled over episodes is this ratio with ``num`` = the sum of
    an episode's values and ``den`` = their count; a plain mean over groups has ``den`` = 1.
    Resamples whose ``den`` sums to 0 (no stretch of that micro-task drawn) are undefined: they
    are left out and counted in ``dropped``. ``method="percentile"`` gives the plain percentile
    interval (for comparison: ``bench/intervals.py``).
    """
    num, den = np.asarray(num, dtype=np.float64), np.asarray(den, dtype=np.float64)
    out: dict[str, float | None] = {"mean": None, "lo": None, "hi": None, "n": int(len(num))}
    out["dropped"] = 0
    if len(num) == 0 or den.sum() <= 0:
        return out
    point = float(num.sum() / den.sum())
    out["mean"] = point
    if len(num) < 2 or n_boot <= 0:
        return out
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(num), (n_boot, len(num)))
    d = den[idx].sum(1)
    ok = d > 0
    vals = num[idx].sum(1)[ok] / d[ok]
    out["dropped"] = int(n_boot - ok.sum())
    if method == "percentile":
        if len(vals):
            a = (1.0 - level) / 2.0
            out["lo"], out["hi"] = (float(v) for v in np.quantile(vals, [a, 1.0 - a]))
        return out
    with np.errstate(divide="ignore", invalid="ignore"):
        jack = (num.sum() - num) / (den.sum() - den)
    jack[(den.sum() - den) <= 0] = np.nan
    ci = bca_interval(vals, point, jack, level, n=len(num))
    if ci is not None:
        out["lo"], out["hi"] = ci
    return out


def _finite(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
