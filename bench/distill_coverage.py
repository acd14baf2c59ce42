"""Where a distillation's rollouts take the gripper, against where trained policies take it.

A student's reward has order only on states like its data's. This prints, for each rollout kind
of ``rmtl distill`` (``distill.kinds``, ``wander`` included) and for each trained run given, the
gripper's furthest point from its start, its closest approach to the object, its mean distance to
the object and the lowest and highest gripper height, averaged over rollouts at one start
difficulty (seeds 500.., the policy's actions stochastic, as the on-policy refresh plays them).
The state is read back from the simulator; nothing is rendered but one 16-px view (the env needs
a camera), so it takes seconds per rollout.

    .venv/bin/python bench/distill_coverage.py [--preset surrogate] [--rollouts 8]
        [--difficulty 1] [--hold 10] [--policy RUN_OR_CHECKPOINT ...]
"""

from __future__ import annotations

import argparse

import numpy as np

KINDS = ("expert", "failed", "noisy", "random", "wander")
COLUMNS = ("furthest from start", "closest to object", "mean to object", "lowest z", "highest z")


def reach(task, S) -> tuple[float, ...]:
    g = S[:, task.obs_slices["grip_pos"]]
    d = np.linalg.norm(g - S[:, task.obs_slices["object_pos"]], axis=1)
    return (
        float(np.linalg.norm(g - g[0], axis=1).max()),
        float(d.min()),
        float(d.mean()),
        float(g[:, 2].min()),
        float(g[:, 2].max()),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="surrogate")
    ap.add_argument("--rollouts", type=int, default=8)
    ap.add_argument("--difficulty", type=float, default=1.0)
    ap.add_argument("--hold", type=int, default=10, help="wander: steps each action is held")
    ap.add_argument("--noise", type=float, default=0.5, help="noisy: action noise std")
    ap.add_argument("--policy", nargs="*", default=[], help="trained runs (or checkpoints)")
    a = ap.parse_args()

    import torch

    from rmtl.config.load import load_config
    from rmtl.distill.collect import Job, RolloutActor, collect_rollout
    from rmtl.distill.command import _load_policy
    from rmtl.envs.make import make_env
    from rmtl.phases.rule import RuleSelector
    from rmtl.run.build import make_embedder, make_reward_model

    torch.set_num_threads(1)
    cfg = load_config(a.preset, ["render.views=[front]"])
    task = cfg.task_spec
    if "grip_pos" not in task.obs_slices or "object_pos" not in task.obs_slices:
        raise SystemExit(f"task {cfg.task}: no grip_pos / object_pos in its observation")
    env = make_env(task, cameras=cfg.camera_specs(), resolution=16)
    rm = make_reward_model(cfg, make_embedder(cfg))
    sel = RuleSelector(task, cfg.selector.bins)
    rows = []
    sources = [(k, None) for k in KINDS] + [(p, p) for p in a.policy]
    for name, run in sources:
        policy = _load_policy(cfg, run)[0] if run else None
        got = []
        for s in range(a.rollouts):
            job = Job(s, "policy" if run else name, a.difficulty, 500 + s, s)
            if policy is not None:
                policy.seed(job.seed)
                actor = policy
            else:
                actor = RolloutActor(task, name, a.noise, s, np.random.default_rng([s, 1]), a.hold)
            _, _, S, _, _ = collect_rollout(env, task, sel, rm, job, actor, None, True)
            got.append(reach(task, S))
        rows.append((name, np.mean(got, axis=0)))
    env.close()
    print(
        f"task {cfg.task}, d = {a.difficulty}, {a.rollouts} rollouts each, played to the horizon; "
        "metres, means over rollouts"
    )
    print("| source | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for name, m in rows:
        print(f"| {name} | " + " | ".join(f"{x:.3f}" for x in m) + " |")


if __name__ == "__main__":
    main()
