"""Coverage of the reward report's 95% intervals at small episode counts: percentile vs BCa.

Each trial draws N episodes from a known population, computes the report's pooled ratio (sum of
per-stretch values / number of stretches, as VOC per micro-task is pooled) with its interval,
and checks whether the interval holds the population's value. Stretch values are skewed like
per-stretch Spearman correlations of a fair reward (2 * Beta(4, 1.5) - 1, mean 0.455); an
episode has 1 + Poisson(0.8) stretches ("common" micro-task) or, with probability 0.4, none
("rare" micro-task: resamples that draw none are undefined and dropped).

    .venv/bin/python bench/intervals.py [--n 10 20 40] [--trials 2000] [--boot 1000]

Prints, per case and N, the coverage of each method (target 0.95) with its Monte-Carlo
standard error, the mean width, the share of resamples dropped, and the ratio judged by:
|coverage - 0.95| of BCa / of the percentile interval (< 1: BCa is the more honest).
"""

from __future__ import annotations

import argparse

import numpy as np

from rmtl.eval.quality import bootstrap_ratio

A, B = 4.0, 1.5
TRUE = 2 * A / (A + B) - 1


def draw(rng, n: int, rare: bool) -> tuple[np.ndarray, np.ndarray]:
    m = 1 + rng.poisson(0.8, n)
    if rare:
        m = m * (rng.random(n) < 0.6)
    num = np.array([np.sum(2 * rng.beta(A, B, k) - 1) for k in m])
    return num, m.astype(float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--boot", type=int, default=1000)
    args = ap.parse_args()
    print("| case | episodes | method | coverage (± MC s.e.) | mean width | dropped |")
    print("|---|---|---|---|---|---|")
    ratios = []
    for rare in (False, True):
        for n in args.n:
            rng = np.random.default_rng(1000 * n + rare)
            res = {"percentile": [], "bca": []}
            for t in range(args.trials):
                num, den = draw(rng, n, rare)
                if den.sum() == 0:
                    continue
                for method in res:
                    r = bootstrap_ratio(num, den, args.boot, seed=t, method=method)
                    if r["lo"] is None:
                        continue
                    res[method].append(
                        (r["lo"] <= TRUE <= r["hi"], r["hi"] - r["lo"], r["dropped"] / args.boot)
                    )
            cov = {}
            for method, rows in res.items():
                hit = np.array([h for h, _, _ in rows], float)
                cov[method] = hit.mean()
                se = np.sqrt(cov[method] * (1 - cov[method]) / len(hit))
                width = np.mean([w for _, w, _ in rows])
                dropped = np.mean([d for _, _, d in rows])
                case = "rare micro-task" if rare else "common micro-task"
                print(
                    f"| {case} | {n} | {method} | {cov[method]:.3f} ± {se:.3f} | {width:.3f} | "
                    f"{dropped:.1%} |"
                )
            ratios.append(abs(cov["bca"] - 0.95) / max(abs(cov["percentile"] - 0.95), 1e-9))
    print(
        "ratio judged by, per row pair: |coverage - 0.95| BCa / percentile = "
        + ", ".join(f"{r:.2f}" for r in ratios)
    )


if __name__ == "__main__":
    main()
