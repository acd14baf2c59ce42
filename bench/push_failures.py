"""How a push run's episodes fail: success by the cube's starting distance to the goal, and where
the failed episodes leave the cube (paired seeds, the rule selecting, d = 1 unless told).

    .venv/bin/python bench/push_failures.py RUN_DIR [--episodes 200] [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rmtl.eval.evaluate import eval_stack
from rmtl.run.build import make_selector
from rmtl.run.checkpoint import load_checkpoint_for_eval


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", type=float, default=1.0)
    a = ap.parse_args()
    cfg, model, obs_rms, _ = load_checkpoint_for_eval(Path(a.run), warn=print)
    if cfg.task != "fetch_push":
        raise SystemExit(f"{a.run}: a {cfg.task} run; this reads fetch_push's outcomes")
    venv, _ = eval_stack(
        cfg, make_selector(cfg), obs_rms, 10.0, a.seed, a.episodes, a.difficulty, 8, 0
    )
    eps: dict[int, dict] = {}
    finished = 0
    obs = venv.reset()
    try:
        while finished < a.episodes:
            act, _ = model.predict(obs, deterministic=True)
            obs, _, dones, infos = venv.step(act)
            for j, info in enumerate(infos):
                e = info["rmtl/episode"]
                if e < 0:
                    continue
                s = eps.setdefault(e, {"success": False, "goal": [], "phase": []})
                s["success"] |= bool(info["rmtl/success"])
                s["goal"].append(info["rmtl/goal_distance"])
                s["phase"].append(info["rmtl/phase"])
                finished += bool(dones[j])
    finally:
        venv.close()
    ep = [eps[i] for i in sorted(eps)]
    fail = [s for s in ep if not s["success"]]
    start = np.array([s["goal"][0] for s in ep])
    succ = np.array([s["success"] for s in ep])
    print(f"{len(ep)} episodes, {int(succ.sum())} successes, {len(fail)} failures")
    for lo, hi in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 1.0)):
        m = (start >= lo) & (start < hi)
        rate = f"{succ[m].mean():.2f}" if m.any() else "—"
        print(
            f"  cube starting {lo:.1f}-{hi:.1f} m from the goal: {m.sum()} episodes, success {rate}"
        )
    if not fail:
        return
    end = np.array([s["goal"][-1] for s in fail])
    nearest = np.array([min(s["goal"]) for s in fail])
    first = np.array([s["goal"][0] for s in fail])
    q = np.round(np.quantile(end, [0.25, 0.5, 0.75]), 3)
    print(f"failures: cube-goal distance at the end, quartiles (m): {q.tolist()}")
    print(f"  within 5 cm at some step, not held for the streak: {np.mean(nearest < 0.05):.2f}")
    print(
        f"  nearest 5-10 cm: {np.mean((nearest >= 0.05) & (nearest < 0.10)):.2f}; "
        f"never within 10 cm: {np.mean(nearest >= 0.10):.2f}"
    )
    print(f"  nearer the goal at the end than at the start: {np.mean(end < first):.2f}")
    share = [np.mean(s["phase"]) for s in fail], [np.mean(s["phase"]) for s in ep if s["success"]]
    print(
        f"  share of steps in push: failures {np.mean(share[0]):.2f}, successes {np.mean(share[1]):.2f}"
    )
    print(f"  episode length of failures: {np.mean([len(s['goal']) for s in fail]):.1f}")


if __name__ == "__main__":
    main()
