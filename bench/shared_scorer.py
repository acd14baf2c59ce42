"""The shared VLM scorer (``vlm.backend: ray``) against one model per run, side by side.

For K concurrent smoke trials (6 rendered views, RANDOM-weight PE-Core-T-16-384, PPO), each run
once with its own in-process model and once sending its frames to one shared Ray actor, this
prints the memory of everything involved (proportional set size, PSS, summed over every trial's
process tree and the actor: shared pages are split between the processes that map them, so the
sum is the machine's real cost) and the env steps per second summed over the trials. It then
checks that trial i trained identically in both modes (same reward and loss rows: the scores are
the same bits).

    .venv/bin/python bench/shared_scorer.py [--k 2 4] [--steps 480] [--out /tmp/shared-bench]

Judged by: the PSS ratio shared / own at each K (lower is better) and the steps/s ratio
(steady state, after start-up). The saving is (K - 1) copies of the model's weights minus one
actor process: PE-Core-T-16-384 has 70M parameters (0.26 GiB in fp32, most of it the text
tower), PE-Core-bigG-14-448 2,419M (9.0 GiB in fp32, 4.5 GiB in bf16), counted on the meta device.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        kids.setdefault(ppid, []).append(int(d))
    return kids


def tree(pids: list[int]) -> set[int]:
    kids = _children()
    out, todo = set(), list(pids)
    while todo:
        p = todo.pop()
        if p in out:
            continue
        out.add(p)
        todo += kids.get(p, [])
    return out


def pss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


class Sampler(threading.Thread):
    """Peak of the summed PSS of the given root processes' trees, sampled every 0.5 s."""

    def __init__(self, roots):
        super().__init__(daemon=True)
        self.roots = roots
        self.peak_kb = 0
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            total = sum(pss_kb(p) for p in tree(self.roots()))
            self.peak_kb = max(self.peak_kb, total)
            time.sleep(0.5)


def run_k(k: int, backend: str, steps: int, out: Path, env: dict, actor_pid) -> dict:
    procs = []
    base = out / f"{backend}-k{k}"
    shutil.rmtree(base, ignore_errors=True)
    t0 = time.perf_counter()
    for i in range(k):
        cmd = [
            sys.executable, "-m", "rmtl.cli", "train", "smoke",
            "--set", f"run.name=t{i}", "--set", f"run.out_dir={base}",
            "--set", f"run.total_steps={steps}", "--set", "eval.every_steps=0",
            "--set", "run.checkpoint_every=1000000", "--set", "run.threads=1",
            "--set", "run.progress=false", "--set", f"vlm.backend={backend}",
            "--set", "run.seed=0",
        ]  # fmt: skip
        log = open(base.parent / f"{backend}-k{k}-t{i}.log", "w")  # noqa: SIM115
        procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env))
    roots = lambda: [p.pid for p in procs] + ([actor_pid] if actor_pid else [])  # noqa: E731
    sampler = Sampler(roots)
    sampler.start()
    rcs = [p.wait() for p in procs]
    wall = time.perf_counter() - t0
    sampler.stop.set()
    sampler.join()
    if any(rcs):
        raise SystemExit(f"{backend} K={k}: a trial failed (logs in {base.parent})")
    rows = []
    for i in range(k):
        lines = (base / f"t{i}" / "metrics.jsonl").read_text().splitlines()
        rows.append([json.loads(x) for x in lines])
    # steady state: from each trial's first metrics row (after start-up) to its last
    steady = sum(
        (r[-1]["env_steps"] - r[0]["env_steps"]) / max(r[-1]["time_s"] - r[0]["time_s"], 1e-9)
        for r in rows
        if len(r) > 1
    )
    return {
        "backend": backend,
        "k": k,
        "wall_s": wall,
        "peak_pss_gib": sampler.peak_kb / 2**20,
        "steps_per_s": steady,
        "steps_per_s_wall": sum(r[-1]["env_steps"] for r in rows) / wall,
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--steps", type=int, default=480, help="env steps per trial")
    ap.add_argument("--out", default="/tmp/rmtl-shared-bench")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    import ray

    from rmtl.config.load import load_config
    from rmtl.train.callbacks import TIMING_COLUMNS
    from rmtl.vlm import shared

    ray.init(namespace=shared.NAMESPACE, include_dashboard=False, log_to_driver=False)
    env = dict(os.environ, RAY_ADDRESS=ray.get_runtime_context().gcs_address, MUJOCO_GL="egl")
    results = []
    for k in args.k:
        for backend in ("local", "ray"):
            actor_pid = None
            if backend == "ray":  # the actor every trial will find (same model, same seed)
                cfg = load_config("smoke", ["vlm.backend=ray"])
                e = shared.RayEmbedder(cfg.vlm, cfg.run.seed)
                actor_pid = e.info["pid"]
            r = run_k(k, backend, args.steps, out, env, actor_pid)
            if backend == "ray":
                r["actor"] = e.stats()
                shared.stop_shared_embedders()
                time.sleep(1.0)
            results.append(r)
            print(
                f"K={k} {'shared' if backend == 'ray' else 'own model':>9}: peak PSS "
                f"{r['peak_pss_gib']:.2f} GiB, {r['steps_per_s']:.1f} env steps/s after "
                f"start-up ({r['steps_per_s_wall']:.1f} over the wall {r['wall_s']:.0f} s)",
                flush=True,
            )
    print("\n| K | PSS own model (GiB) | PSS shared (GiB) | ratio | steps/s own | steps/s "
          "shared | ratio | identical training |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for k in args.k:
        own, sh = (next(r for r in results if r["k"] == k and r["backend"] == b)
                   for b in ("local", "ray"))  # fmt: skip
        same = all(
            [{a: v for a, v in row.items() if a not in TIMING_COLUMNS} for row in ro]
            == [{a: v for a, v in row.items() if a not in TIMING_COLUMNS} for row in rs]
            for ro, rs in zip(own["rows"], sh["rows"])
        )
        print(
            f"| {k} | {own['peak_pss_gib']:.2f} | {sh['peak_pss_gib']:.2f} | "
            f"{sh['peak_pss_gib'] / own['peak_pss_gib']:.2f} | {own['steps_per_s']:.1f} | "
            f"{sh['steps_per_s']:.1f} | {sh['steps_per_s'] / own['steps_per_s']:.2f} | "
            f"{'yes' if same else 'NO'} |"
        )
        a = sh["actor"]
        print(
            f"    shared actor: {a['requests']} requests in {a['passes']} forward passes; the "
            f"model's weights {a['param_bytes'] / 2**20:.0f} MiB (each own-model trial holds "
            "a copy)"
        )
    ray.shutdown()


if __name__ == "__main__":
    main()
