"""Soak: the smoke pipeline (6 rendered views, random-weight VLM, shaping, PPO, periodic evals and
checkpoints) for many steps, sampling memory and file descriptors of the learner and its env
workers once per PPO rollout. Prints the growth after warm-up; the target is flat (renderers, GL
contexts and eval envs do not leak).

    .venv/bin/python bench/soak.py --steps 20000 [--warmup 2000] [--out /tmp/soak]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def n_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


class Sampler(BaseCallback):
    def __init__(self, workers: list[int]):
        super().__init__()
        self.workers = workers
        self.rows: list[tuple] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        me = os.getpid()
        self.rows.append(
            (
                int(self.num_timesteps),
                rss_kb(me) / 1024,
                sum(rss_kb(p) for p in self.workers) / 1024,
                n_fds(me),
                sum(n_fds(p) for p in self.workers),
            )
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--warmup", type=int, default=2000)
    ap.add_argument("--out", default=None)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the learner")
    args = ap.parse_args()

    from rmtl.config.load import load_config
    from rmtl.train.stage1 import Stage1Trainer, new_run_dir, write_run_files

    out = args.out or tempfile.mkdtemp(prefix="rmtl-soak-")
    cfg = load_config(
        "smoke",
        [
            f"run.total_steps={args.steps}",
            f"run.out_dir={out}",
            "run.name=soak",
            "run.progress=false",
            "eval.every_steps=2000",
            "run.checkpoint_every=2000",
            f"run.threads={args.threads}",
        ],
    )
    run_dir = new_run_dir(cfg)
    write_run_files(cfg, run_dir, sys.argv)
    trainer = Stage1Trainer(cfg, run_dir)
    trainer.setup()
    procs = getattr(trainer.stack.reward.phaser.venv, "processes", [])  # the SubprocVecEnv
    sampler = Sampler([p.pid for p in procs])
    t0 = time.perf_counter()
    try:
        trainer.train(extra_callbacks=[sampler])
    finally:
        trainer.close()
    wall = time.perf_counter() - t0
    rows = sampler.rows
    warm = next((r for r in rows if r[0] >= args.warmup), rows[0])
    last = rows[-1]
    span = max(last[0] - warm[0], 1)
    print(f"soak: smoke pipeline, {last[0]} env steps in {wall:.0f} s ({len(procs)} env workers)")
    print("  env steps | learner RSS MiB | workers RSS MiB | learner fds | worker fds")
    step = max(1, len(rows) // 10)
    for r in rows[::step] + ([rows[-1]] if (len(rows) - 1) % step else []):
        print(f"  {r[0]:9d} | {r[1]:15.1f} | {r[2]:15.1f} | {r[3]:11d} | {r[4]:10d}")
    print(
        f"growth after warm-up ({warm[0]} -> {last[0]} steps), per 10k env steps: "
        f"learner RSS {(last[1] - warm[1]) / span * 1e4:+.1f} MiB, workers RSS "
        f"{(last[2] - warm[2]) / span * 1e4:+.1f} MiB, learner fds "
        f"{(last[3] - warm[3]) / span * 1e4:+.1f}, worker fds {(last[4] - warm[4]) / span * 1e4:+.1f}"
    )


if __name__ == "__main__":
    main()
