"""The Pusher-v5 example (docs/examples/pusher_sb3.py) trained and evaluated, one row per seed.

    python bench/pusher_example.py --models surrogate,control,env --seeds 0,1 --steps 150000

Pushed: the puck ends an episode within 0.1 m of the goal (it starts 0.19-0.35 m away); reached:
the fingertip came within 0.1 m of the puck. The surrogate rows are PRIVILEGED (the reward reads
state); ``control`` is its zero-signal twin; ``env`` is Pusher-v5's own reward (a reference).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "pusher_sb3.py"
SUCCESS_M = 0.1
REACH_M = 0.1  # the example's reach -> push switch


def load_example():
    spec = importlib.util.spec_from_file_location("pusher_sb3", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def evaluate(ppo, env, episodes: int, seed: int) -> dict:
    final, reach = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed * 1000 + e)
        done, closest = False, np.inf
        while not done:
            obs, _, term, trunc, _ = env.step(ppo.predict(obs, deterministic=True)[0])
            closest = min(closest, float(np.linalg.norm(obs[14:17] - obs[17:20])))
            done = term or trunc
        final.append(float(np.linalg.norm(obs[17:20] - obs[20:23])))
        reach.append(closest)
    final, reach = np.array(final), np.array(reach)
    return {
        "success": float(np.mean(final < SUCCESS_M)),
        "final_distance": float(final.mean()),
        "reached": float(np.mean(reach < REACH_M)),
    }


def make_env(ex, name: str, seed: int):
    """The example's env, or ``env``: Pusher-v5 with its own reward (a state reference)."""
    if name == "env":
        import gymnasium as gym

        return gym.make("Pusher-v5"), False
    env = ex.make_env(name, seed)
    return env, env.model.privileged


def main(argv=None) -> int:
    import torch
    from stable_baselines3 import PPO

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="surrogate,control,env")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--steps", type=int, default=150_000)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--out", default=None, help="append one JSON line per row here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    ex = load_example()
    rows = []
    for name in args.models.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            t0 = time.perf_counter()
            env, privileged = make_env(ex, name, seed)
            ppo = PPO("MlpPolicy", env, seed=seed, device="cpu")
            before = evaluate(ppo, env, args.episodes, seed)
            ppo.learn(args.steps)
            row = {
                "model": name,
                "privileged": privileged,
                "seed": seed,
                "steps": args.steps,
                "episodes": args.episodes,
                "untrained": before,
                **evaluate(ppo, env, args.episodes, seed),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")
    print(
        f"| model | seed | steps | success (final puck-goal < {SUCCESS_M} m) | "
        "final distance (m) | untrained success |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        tag = " (PRIVILEGED)" if r["privileged"] else ""
        print(
            f"| {r['model']}{tag} | {r['seed']} | {r['steps']} | {r['success']:.2f} | "
            f"{r['final_distance']:.3f} | {r['untrained']['success']:.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
