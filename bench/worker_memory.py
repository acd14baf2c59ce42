"""Benchmark: the memory and start-up time of rmtl's env workers against SB3's own.

sb3  = stable_baselines3's ``SubprocVecEnv``: each worker unpickles SB3's ``_worker``, which
       imports stable_baselines3 and so torch (and triton, loaded before GL).
rmtl = ``rmtl.envs.make.make_vec_env(kind="subproc")``: the same protocol from
       ``rmtl.envs.worker``, which imports neither.

Both build ``--envs`` workers of the same task, cameras and resolution, reset and step them
``--steps`` times, then read each worker's private memory (``Private_Dirty`` of
``/proc/PID/smaps_rollup``: what the worker costs on top of shared libraries) and its resident set.
Start-up is the wall time from the constructor to the first reset's observations. Prints both and
the ratio (rmtl / sb3) each is judged by. Linux only.

    python bench/worker_memory.py [--envs 4] [--views 6] [--resolution 96] [--task fetch_lift]
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

import numpy as np

import rmtl  # noqa: F401  (sets MUJOCO_GL=egl)
from rmtl.envs.make import _env_fn, make_vec_env
from rmtl.tasks import get_task


def _mib(pid: int, field: str, name: str) -> float:
    for line in Path(f"/proc/{pid}/{name}").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise KeyError(field)


def measure(kind: str, n: int, kw: dict, steps: int) -> dict:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    t0 = time.perf_counter()
    if kind == "rmtl":
        venv = make_vec_env(n, 0, kind="subproc", **kw)
    else:
        venv = SubprocVecEnv([functools.partial(_env_fn, kw, True)] * n, "forkserver")
        venv.seed(0)
    try:
        venv.reset()
        start = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        shape = (n, *venv.action_space.shape)
        for _ in range(steps):
            venv.step(rng.uniform(-1, 1, shape).astype(np.float32))
        pids = [p.pid for p in venv.processes]
        private = [_mib(p, "Private_Dirty", "smaps_rollup") for p in pids]
        rss = [_mib(p, "VmRSS", "status") for p in pids]
    finally:
        venv.close()
    return {"start_s": start, "private": float(np.mean(private)), "rss": float(np.mean(rss))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--views", type=int, default=6, help="the task's first N cameras")
    ap.add_argument("--resolution", type=int, default=96)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--task", default="fetch_lift")
    a = ap.parse_args()
    task = get_task(a.task)
    cams = list(task.scene.default_views)[: a.views]
    kw = dict(task=task, cameras=cams, resolution=a.resolution)
    print(f"{a.envs} workers of {a.task}, {len(cams)} views at {a.resolution} px, {a.steps} steps")
    got = {k: measure(k, a.envs, kw, a.steps) for k in ("sb3", "rmtl")}
    print("| workers | private MiB / worker | resident MiB / worker | start-up s (all workers) |")
    print("|---|---|---|---|")
    for k, g in got.items():
        print(f"| {k} | {g['private']:.0f} | {g['rss']:.0f} | {g['start_s']:.1f} |")
    s, r = got["sb3"], got["rmtl"]
    print(
        f"ratio rmtl/sb3: private memory {r['private'] / s['private']:.2f}, "
        f"resident {r['rss'] / s['rss']:.2f}, start-up {r['start_s'] / s['start_s']:.2f}"
    )


if __name__ == "__main__":
    main()
