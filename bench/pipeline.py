"""The reward pipeline at paper settings: synchronous vs overlapped scoring, pickled vs shared frames.

Two measurements, each side by side in one run (this machine is shared and noisy):

1. **Transport** per vec-step: ``--envs`` worker processes each hand the learner ``--views`` frames
   of ``--px``^2 px per step, pickled inside ``info`` (SB3's default) or written into the shared
   frame ring (only slot indices in the pipes); the same env without frames gives the step's
   floor, subtracted from both. Judged by: pickled / shared transport time (>= 5x wanted).
2. **Pipeline**: Stage-1 training at paper settings (the ``paper/stage1_rmtl`` preset: 16 envs, the
   task's 6 views rendered at 448 px by MuJoCo in worker processes, PPO) with the *simulated*
   accelerator (``vlm.model: simulated``: a GPU's latency, spent asleep, no model) at each
   ``--latency`` (seconds per 96 images; 0.5 is PE-Core-bigG-14-448 on one H100 at the FLOP bound),
   synchronous and overlapped. The render bound is the same training with an instant VLM; the
   VLM bound is 16 env steps per scored step's latency. Judged by: overlapped env-steps/s over
   the smaller of the two bounds' rates (>= 0.85 wanted), and synchronous for comparison.
   ``--balanced`` adds a latency equal to the measured render-bound step time (both bounds
   equal), where synchronous scoring costs the most. The render bound is measured before and
   after the other configurations (their mean; the machine drifts). Each configuration runs
   ``--rollouts`` PPO rollouts of ``--n-steps`` (the paper's 40) steps per env; the first warms
   up. Overlapped scoring still waits for the last step's score at each rollout's end (PPO needs
   every reward before it updates): latency / n_steps per step.

    MUJOCO_GL=egl .venv/bin/python bench/pipeline.py [--latency 0.5 0.1] [--rollouts 2]
        [--envs 16] [--px 448] [--balanced] [--json OUT.json]

The simulated VLM's numbers are timings of the machinery, never rewards.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


class _FrameEnv(gym.Env):
    """A trivial env that returns ``views`` frames of ``px``^2 per step, like a renderer would:
    in ``info`` (mode ``pickle``), into its frame-ring slot (``shared``), or none (``none``)."""

    def __init__(self, views: int, px: int, sink):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self.frames = np.random.default_rng(0).integers(0, 255, (views, px, px, 3), dtype=np.uint8)
        self.sink, self.mode = sink, "none"

    def set_mode(self, mode: str) -> None:
        self.mode = mode

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(4, np.float32), {}

    def step(self, action):
        info = {}
        if self.mode == "shared":
            slot, view = self.sink.next_view()
            view[:] = self.frames  # what the renderer's readback writes
            info["rmtl/frame_slot"] = slot
        elif self.mode == "pickle":
            info["rmtl/frames"] = self.frames.copy()  # a fresh array per step, as render() gives
        return np.zeros(4, np.float32), 0.0, False, False, info


def transport(n_envs: int, views: int, px: int, steps: int) -> dict:
    """Median learner-side ms per vec-step for: no frames, pickled frames, shared-memory frames
    (one vec env, modes interleaved in rounds so drift hits them alike)."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from rmtl.envs.frames import FrameRing

    ring = FrameRing(n_envs, views, px, px, slots=4)

    def fn(i):
        return lambda: _FrameEnv(views, px, ring.writer(i))

    venv = SubprocVecEnv([fn(i) for i in range(n_envs)], start_method="forkserver")
    venv.reset()
    act = np.zeros((n_envs, 4), np.float32)
    times: dict[str, list[float]] = {"none": [], "pickle": [], "shared": []}
    rounds = 4
    for _ in range(rounds):
        for mode in times:
            venv.env_method("set_mode", mode)
            for t in range(steps // rounds + 2):
                t0 = time.perf_counter()
                venv.step_async(act)
                _, _, _, infos = venv.step_wait()
                if mode == "shared":  # the learner's read: one view of the ring
                    frames = ring.read([i["rmtl/frame_slot"] for i in infos])
                elif mode == "pickle":
                    frames = np.stack([i["rmtl/frames"] for i in infos])
                if mode != "none":
                    assert frames.shape == (n_envs, views, px, px, 3)
                    assert frames[:, :, ::64].sum() > 0
                if t >= 2:
                    times[mode].append(time.perf_counter() - t0)
    venv.close()
    ring.close()
    out = {m: 1000 * float(np.median(v)) for m, v in times.items()}
    floor = out["none"]
    res = {
        "mb_per_step": n_envs * views * px * px * 3 / 1e6,
        "floor_ms": floor,
        "pickle_ms": out["pickle"] - floor,
        "shared_ms": out["shared"] - floor,
        "pickle_step_ms": out["pickle"],
        "shared_step_ms": out["shared"],
    }
    # A transport cost at or below the no-frames floor is noise (tiny frames, a busy machine):
    # no ratio then, rather than a negative or huge one.
    measurable = res["pickle_ms"] > 0 and res["shared_ms"] > 0
    res["ratio"] = res["pickle_ms"] / res["shared_ms"] if measurable else None
    return res


def pipeline(
    latency: float, overlap: bool, args, out_dir: Path, vlm: list[str] | None = None
) -> dict:
    """One short Stage-1 training at paper settings; env-steps/s and where the time went.

    ``vlm``: overrides for a real VLM (``bench/gpu.py``) instead of the simulated one."""
    from rmtl.config.load import load_config
    from rmtl.train.run import run_training

    name = f"lat{latency:g}-{'over' if overlap else 'sync'}-{time.time_ns()}"
    steps = args.rollouts * args.n_steps * args.envs
    if vlm is None:
        vlm = [
            "vlm.model=simulated",
            f"vlm.simulated.latency_s={latency}",
            "vlm.simulated.images=96",
            f"vlm.simulated.image_size={args.px}",
        ]
    views = getattr(args, "view_names", None)  # None: the task's 6 views
    cfg = load_config(
        "paper/stage1_rmtl",
        [
            *vlm,
            *([f"render.views=[{','.join(views)}]"] if views else []),
            f"vlm.overlap={'true' if overlap else 'false'}",
            f"env.n_envs={args.envs}",
            "env.vec_env=subproc",
            f"ppo.n_steps={args.n_steps}",
            f"ppo.batch_size={args.n_steps * args.envs}",
            f"run.total_steps={steps}",
            "run.checkpoint_every=0",
            "eval.every_steps=0",
            "run.progress=false",
            "run.tensorboard=false",
            f"run.threads={args.threads}",
            f"run.out_dir={out_dir}",
            f"run.name={name}",
        ],
    )
    run_training(cfg, argv=["bench/pipeline.py"])
    rows = [json.loads(x) for x in (out_dir / name / "metrics.jsonl").read_text().splitlines()]
    rows = rows[1:] if len(rows) > 1 else rows  # the first rollout warms up (GL contexts, caches)
    n = sum(args.n_steps * args.envs for _ in rows)
    keys = ("rollout_s", "reward_s", "reward_wait_s", "render_cpu_s", "update_s")
    tot = {k: sum(r[k] or 0.0 for r in rows) for k in keys}
    wall = tot["rollout_s"] + tot["update_s"]
    return {
        "latency_s_per_96": latency,
        "overlap": overlap,
        "env_steps": n,
        "steps_per_s": n / wall,
        "ms_per_vec_step": 1000 * wall / (n / args.envs),
        "render_cpu_ms_per_vec_step": 1000 * tot["render_cpu_s"] / (n / args.envs),
        "scoring_ms_per_vec_step": 1000 * tot["reward_s"] / (n / args.envs),
        "waiting_ms_per_vec_step": 1000 * tot["reward_wait_s"] / (n / args.envs),
        "ppo_update_ms_per_vec_step": 1000 * tot["update_s"] / (n / args.envs),
    }


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_table(rows: list[dict]) -> None:
    """The pipeline rows as a markdown table (the render bound: a row's own, else the first
    row's rate)."""
    first = rows[0]["steps_per_s"]
    print(
        "| VLM latency (s / 96 img) | path | env-steps/s | ms / vec-step | render (CPU, summed "
        "over workers) | scoring | learner waits | PPO update | VLM bound | render bound | "
        "/ min(bounds) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {_fmt(r['latency_s_per_96'], 'g')} | {r['kind']} | {r['steps_per_s']:.2f} | "
            f"{r['ms_per_vec_step']:.0f} | {r['render_cpu_ms_per_vec_step']:.0f} ms | "
            f"{r['scoring_ms_per_vec_step']:.0f} ms | {r['waiting_ms_per_vec_step']:.0f} ms | "
            f"{r['ppo_update_ms_per_vec_step']:.0f} ms | "
            f"{_fmt(r.get('vlm_bound_steps_per_s'), '.1f')} | "
            f"{r.get('render_bound_steps_per_s', first):.2f} | "
            f"{_fmt(r.get('ratio_to_bound'), '.2f')} |"
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--latency", type=float, nargs="+", default=[0.5, 0.1])
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--views", type=int, default=6, help="views per env in the transport probe")
    ap.add_argument("--px", type=int, default=448)
    ap.add_argument(
        "--n-steps", type=int, default=40, help="PPO steps per env per rollout (the paper: 40)"
    )
    ap.add_argument(
        "--rollouts", type=int, default=2, help="per configuration (the first warms up)"
    )
    ap.add_argument("--transport-steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the learner")
    ap.add_argument("--skip-pipeline", action="store_true")
    ap.add_argument(
        "--balanced",
        action="store_true",
        help="also a latency equal to the measured render-bound step time",
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")

    print(f"transport: {args.envs} envs x {args.views} views x {args.px}^2 px per vec-step")
    tr = transport(args.envs, args.views, args.px, args.transport_steps)
    print(
        f"  {tr['mb_per_step']:.1f} MB/vec-step; step floor {tr['floor_ms']:.1f} ms; transport: "
        f"pickled {tr['pickle_ms']:.1f} ms, shared memory {tr['shared_ms']:.1f} ms "
        + (
            f"-> ratio pickled/shared {tr['ratio']:.1f}x"
            if tr["ratio"] is not None
            else "-> ratio pickled/shared: none (a cost within the floor's noise)"
        )
    )
    result = {"transport": tr, "pipeline": [], "config": vars(args) | {"json": str(args.json)}}
    if not args.skip_pipeline:
        with tempfile.TemporaryDirectory(prefix="rmtl-pipeline-") as tmp:
            out = Path(tmp)
            bound = pipeline(0.0, False, args, out)  # an instant VLM: the envs' own rate
            bound["kind"] = "render-bound (instant VLM)"
            result["pipeline"].append(bound)
            print(
                f"render bound: {bound['steps_per_s']:.2f} env-steps/s "
                f"({bound['ms_per_vec_step']:.0f} ms/vec-step)",
                flush=True,
            )
            lats = list(args.latency)
            if args.balanced:  # a VLM exactly as slow as the envs: where the overlap matters most
                per_step = bound["ms_per_vec_step"] / 1000
                lats.append(round(per_step * 96 / (args.envs * 6), 3))
            rows = []
            for lat in lats:
                for overlap in (False, True):
                    r = pipeline(lat, overlap, args, out)
                    r["kind"] = "overlapped" if overlap else "synchronous"
                    r["vlm_bound_steps_per_s"] = args.envs / (lat * args.envs * 6 / 96)
                    rows.append(r)
                    print(
                        f"  {lat:g} s, {r['kind']}: {r['steps_per_s']:.2f} env-steps/s", flush=True
                    )
            # the render bound again at the end: the machine drifts, so the bound is their mean
            again = pipeline(0.0, False, args, out)
            again["kind"] = "render-bound again (instant VLM)"
            render_rate = (bound["steps_per_s"] + again["steps_per_s"]) / 2
            for r in rows:
                r["render_bound_steps_per_s"] = render_rate
                r["ratio_to_bound"] = r["steps_per_s"] / min(
                    render_rate, r["vlm_bound_steps_per_s"]
                )
            result["pipeline"] += [*rows, again]
            result["render_bound_steps_per_s"] = render_rate
        print()
        print_table(result["pipeline"])
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
