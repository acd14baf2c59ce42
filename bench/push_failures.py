"""How a push run's episodes fail: success by the cube's starting distance to the goal, and where
the failed episodes leave the cube (paired seeds, the rule selecting, d = 1 unless told).

    .venv/bin/python bench/push_failures.py RUN_DIR [--episodes 200] [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rmtl.eval.evaluate import evaluate
from rmtl.run.checkpoint import load_checkpoint_for_eval
from rmtl.tasks import get_task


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
    goal: dict[int, list[float]] = {}  # per episode: the cube's distance to the goal, per step
    phase: dict[int, list[int]] = {}
    pose: dict[int, list[float]] = {}  # the grip's distance to the pushing pose, per step

    def on_step(ep, info):
        goal.setdefault(ep, []).append(info["rmtl/goal_distance"])
        phase.setdefault(ep, []).append(info["rmtl/phase"])
        pose.setdefault(ep, []).append(info["rmtl/pose_distance"])

    res, _ = evaluate(model, cfg, obs_rms, a.episodes, a.seed, a.difficulty, on_step=on_step)
    succ = np.array(res.episode_success)
    g = [goal[i] for i in sorted(goal)]
    push = get_task(cfg.task).n_phases - 1  # the last micro-task (two or three micro-tasks)
    ph = [np.mean(np.asarray(phase[i]) == push) for i in sorted(phase)]
    start = np.array([x[0] for x in g])
    print(f"{len(g)} episodes, {int(succ.sum())} successes, {int((~succ).sum())} failures")
    for lo, hi in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 1.0)):
        m = (start >= lo) & (start < hi)
        rate = f"{succ[m].mean():.2f}" if m.any() else "—"
        print(
            f"  cube starting {lo:.1f}-{hi:.1f} m from the goal: {m.sum()} episodes, success {rate}"
        )
    fail = [x for x, ok in zip(g, succ) if not ok]
    if not fail:
        return
    end = np.array([x[-1] for x in fail])
    nearest = np.array([min(x) for x in fail])
    first = np.array([x[0] for x in fail])
    q = np.round(np.quantile(end, [0.25, 0.5, 0.75]), 3)
    print(f"failures: cube-goal distance at the end, quartiles (m): {q.tolist()}")
    print(f"  within 5 cm at some step, not held for the streak: {np.mean(nearest < 0.05):.2f}")
    print(
        f"  nearest 5-10 cm: {np.mean((nearest >= 0.05) & (nearest < 0.10)):.2f}; "
        f"never within 10 cm: {np.mean(nearest >= 0.10):.2f}"
    )
    print(f"  nearer the goal at the end than at the start: {np.mean(end < first):.2f}")
    ph_f = np.mean([p for p, ok in zip(ph, succ) if not ok])
    ph_s = np.mean([p for p, ok in zip(ph, succ) if ok])
    print(f"  share of steps in push: failures {ph_f:.2f}, successes {ph_s:.2f}")
    print(f"  episode length of failures: {np.mean([len(x) for x in fail]):.1f}")
    # Steps that knock the cube away: where was the grip (pushing, or still approaching)?
    for name, keep in (("failures", False), ("successes", True)):
        away = [
            np.asarray(pose[i][1:])[np.diff(goal[i]) > 0.005]
            for i, ok in zip(sorted(goal), succ)
            if ok == keep
        ]
        p = np.concatenate(away) if away else np.zeros(0)
        if len(p):
            q = np.round(np.quantile(p, [0.25, 0.5, 0.75]), 3).tolist()
            print(
                f"  {name}: {len(p)} steps moved the cube > 5 mm away from the goal; grip-to-pose "
                f"distance at them, quartiles (m): {q}; not in push (> push edge): "
                f"{np.mean(p > cfg.selector.bins[0]):.2f}"
            )


if __name__ == "__main__":
    main()
