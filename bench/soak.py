"""Soak: a preset's whole pipeline (env workers, reward, shaping, PPO, periodic evaluations and
checkpoints) for many steps, sampling memory and file descriptors of the learner and its env
workers every ``--every`` env steps. Prints the samples and the growth after warm-up (a least-
squares slope over the samples, per 10k steps, and the end-to-end change); the target is flat.

    .venv/bin/python bench/soak.py --preset oracle --steps 100000 --every 5000   # < 1 h here
    .venv/bin/python bench/soak.py --preset smoke --steps 20000 --every 2000      # renders, VLM
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def n_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


class Sampler(BaseCallback):
    def __init__(self, workers: list[int], every: int):
        super().__init__()
        self.workers = workers
        self.every = every
        self.next = 0
        self.rows: list[tuple] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self.num_timesteps < self.next:
            return
        self.next = (self.num_timesteps // self.every + 1) * self.every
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
    ap.add_argument("--preset", default="oracle")
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--every", type=int, default=5000, help="sample every N env steps")
    ap.add_argument("--warmup", type=int, default=10000)
    ap.add_argument("--out", default=None)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the learner")
    args = ap.parse_args()

    from rmtl.config.load import load_config
    from rmtl.train.stage1 import Stage1Trainer, new_run_dir, write_run_files

    out = args.out or tempfile.mkdtemp(prefix="rmtl-soak-")
    every = max(2000, args.steps // 20)  # evaluations and checkpoints during the soak
    cfg = load_config(
        args.preset,
        [
            f"run.total_steps={args.steps}",
            f"run.out_dir={out}",
            "run.name=soak",
            "run.progress=false",
            f"eval.every_steps={every}",
            f"run.checkpoint_every={every}",
            f"run.threads={args.threads}",
        ],
    )
    run_dir, _ = new_run_dir(cfg)
    write_run_files(cfg, run_dir, sys.argv)
    trainer = Stage1Trainer(cfg, run_dir)
    trainer.setup()
    procs = getattr(trainer.stack.reward.phaser.venv, "processes", [])  # the SubprocVecEnv
    sampler = Sampler([p.pid for p in procs], args.every)
    t0 = time.perf_counter()
    try:
        trainer.train(extra_callbacks=[sampler])
    finally:
        trainer.close()
    wall = time.perf_counter() - t0
    rows = sampler.rows
    warm = [r for r in rows if r[0] >= args.warmup] or rows
    first, last = warm[0], warm[-1]
    span = max(last[0] - first[0], 1)
    print(
        f"soak: {cfg.preset} pipeline, {rows[-1][0]} env steps in {wall:.0f} s "
        f"({len(procs)} env worker processes)"
    )
    print("  env steps | learner RSS MiB | workers RSS MiB | learner fds | worker fds")
    for r in rows:
        print(f"  {r[0]:9d} | {r[1]:15.1f} | {r[2]:15.1f} | {r[3]:11d} | {r[4]:10d}")
    x = np.array([r[0] for r in warm], dtype=float)

    def slope(col: int) -> float:
        y = np.array([r[col] for r in warm], dtype=float)
        return float(np.polyfit(x, y, 1)[0] * 1e4) if len(x) > 1 else float("nan")

    print(
        f"after warm-up ({first[0]} -> {last[0]} steps, {len(warm)} samples), per 10k env steps "
        f"(least-squares slope; end to end in brackets): learner RSS {slope(1):+.1f} MiB "
        f"[{(last[1] - first[1]) / span * 1e4:+.1f}], workers RSS {slope(2):+.1f} MiB "
        f"[{(last[2] - first[2]) / span * 1e4:+.1f}], learner fds {slope(3):+.2f}, worker fds "
        f"{slope(4):+.2f}"
    )


if __name__ == "__main__":
    main()
