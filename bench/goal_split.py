"""Success of a trained run split by where its goal is: on the table or in the air.

For tasks with a goal (``fetch_pick_place``): the paired-seed evaluation of ``rmtl eval`` (same
seeds, d = 1 unless told), then each episode's goal read back from a reset with the same seed,
and success with a 95% Wilson interval for goals on the table and goals above it.

    .venv/bin/python bench/goal_split.py RUN_DIR [--episodes 200] [--seed 0] [--air 0.01]
"""

from __future__ import annotations

import argparse

import numpy as np

from rmtl.envs.make import make_env
from rmtl.eval.evaluate import evaluate, pick_selector, wilson_interval
from rmtl.run.checkpoint import load_checkpoint_for_eval


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", type=float, default=1.0)
    ap.add_argument("--air", type=float, default=0.01, help="metres above rest that count as air")
    a = ap.parse_args()
    from pathlib import Path

    cfg, model, obs_rms, ckpt = load_checkpoint_for_eval(Path(a.run), warn=print)
    sel = pick_selector(cfg, ckpt, "run")
    res, _ = evaluate(model, cfg, obs_rms, a.episodes, a.seed, a.difficulty, selector=sel)
    env = make_env(cfg.task_spec, max_episode_steps=cfg.env.max_episode_steps)
    try:
        heights = []
        for i in range(a.episodes):
            obs, _ = env.reset(seed=a.seed + i, options={"difficulty": a.difficulty})
            heights.append(float(obs["desired_goal"][2]) - env.rest_height)
    finally:
        env.close()
    air = np.asarray(heights) > a.air
    ok = np.asarray(res.episode_success)
    label = cfg.reward_tag  # DISTILLED and/or PRIVILEGED, as rmtl eval marks it
    lo, hi = res.ci95
    print(
        f"{ckpt}{label}: success {res.success_rate:.3f} [{lo:.3f}, {hi:.3f}] over {a.episodes} "
        f"paired seeds, d={a.difficulty}; "
        + ", ".join(f"{k} {v:.3f}" for k, v in res.outcome_rates.items())
        + f"; micro-task shares {[round(x, 2) for x in res.phase_share]}"
    )
    for name, m in (("goal on the table", ~air), ("goal in the air", air)):
        k, n = int(ok[m].sum()), int(m.sum())
        lo, hi = wilson_interval(k, n)
        print(f"  {name}: {k}/{n} = {k / max(n, 1):.3f} [{lo:.3f}, {hi:.3f}]")


if __name__ == "__main__":
    main()
