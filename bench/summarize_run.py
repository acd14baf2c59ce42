"""Print a run directory's eval curve, wall time, steps/s and where the time went.

    python bench/summarize_run.py RUN_DIR

Time split (summed over the run's PPO rollouts, from metrics.jsonl):
  rollout  = wall time collecting rollouts (env stepping incl. rendering, plus the reward),
  reward   = of which, learner-side reward computation (the VLM forward for VLM presets),
  env      = rollout - reward (stepping + rendering in the env workers, IPC),
  update   = PPO updates,
  render   = rendering CPU time summed over env workers (they run in parallel, so it can
             exceed its share of wall time).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(p: Path) -> list[dict]:
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.exists() else []


def main() -> None:
    run = Path(sys.argv[1])
    m, ev = rows(run / "metrics.jsonl"), rows(run / "eval.jsonl")
    if not m:
        sys.exit(f"{run}: no metrics.jsonl")
    print(f"run {run}")
    print("eval success vs env steps:")
    for r in ev:
        lo, hi = r["ci95"]
        print(
            f"  {r['env_steps']:>8}  {r['success_rate']:.3f}  (95% CI {lo:.3f}-{hi:.3f}, {r['episodes']} ep, d={r['difficulty']})"
        )
    for line in rows(run / "curriculum.jsonl"):
        print(f"  curriculum stage {line['stage'] + 1} entered at {line['env_steps']} env steps")
    wall = m[-1]["time_s"]
    steps = m[-1]["env_steps"] - (
        m[0]["env_steps"] - round(m[0]["steps_per_s"] * m[0]["rollout_s"])
    )
    tot = {
        k: sum((r.get(k) or 0.0) for r in m)
        for k in ("rollout_s", "reward_s", "update_s", "render_cpu_s")
    }
    print(
        f"env steps {m[-1]['env_steps']}, wall {wall:.0f} s (training loop, incl. evals), "
        f"{steps / wall:.1f} env-steps/s overall"
    )
    busy = tot["rollout_s"] + tot["update_s"]
    print("time split of rollout+update wall time:")
    print(
        f"  env stepping + rendering {tot['rollout_s'] - tot['reward_s']:8.1f} s  {(tot['rollout_s'] - tot['reward_s']) / busy:6.1%}"
    )
    print(f"  reward (VLM)             {tot['reward_s']:8.1f} s  {tot['reward_s'] / busy:6.1%}")
    print(f"  PPO update               {tot['update_s']:8.1f} s  {tot['update_s'] / busy:6.1%}")
    print(f"  (render CPU time summed over env workers: {tot['render_cpu_s']:.1f} s)")


if __name__ == "__main__":
    main()
