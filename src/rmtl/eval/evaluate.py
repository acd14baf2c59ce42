"""Paired-seed evaluation of a worker with a micro-task selector.

Episode ``i`` is reset with seed ``seed + i`` and a fixed difficulty, so every policy evaluated
on the same seeds starts from the same initial states (paired comparisons). Success is geometric
(the env's criterion), so evaluation needs neither rendering nor the VLM. Observations are
normalised with the *checkpoint's* VecNormalize statistics, frozen.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rmtl.errors import RmtlError


@dataclass
class EvalResult:
    episodes: int
    success_rate: float
    ci95: tuple[float, float]
    reached_rate: float
    grasped_rate: float
    lifted_rate: float
    mean_steps_to_success: float | None
    mean_episode_length: float
    difficulty: float
    seed: int
    selector: str
    phase_share: list[float]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ci95"] = list(self.ci95)
        return d


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def normalize_obs(obs: dict, obs_rms: dict | None, clip: float, eps: float = 1e-8) -> dict:
    """What a frozen VecNormalize does to a dict observation (phase one-hot left as is)."""
    if obs_rms is None:
        return obs
    out = dict(obs)
    for k, rms in obs_rms.items():
        out[k] = np.clip((obs[k] - rms.mean) / np.sqrt(rms.var + eps), -clip, clip)
    return out


def evaluate(
    model,
    cfg,
    obs_rms: dict | None,
    episodes: int,
    seed: int,
    difficulty: float,
    n_envs: int = 8,
    deterministic: bool = True,
    clip_obs: float = 10.0,
    selector=None,
    record_frames: int = 0,
    progress: bool = False,
) -> tuple[EvalResult, list]:
    """Run ``episodes`` paired-seed episodes; return the result and (optionally) frames.

    Args:
        model: An SB3 policy holder with ``predict``.
        cfg: The run's :class:`~rmtl.config.schema.Config`.
        obs_rms: ``VecNormalize.obs_rms`` of the checkpoint (None if not normalised).
        episodes: Number of episodes.
        seed: Seed of episode 0; episode i uses ``seed + i``.
        difficulty: Start difficulty of every episode.
        n_envs: Envs stepped in lockstep (in this process).
        deterministic: Use the mean action.
        clip_obs: VecNormalize's clip.
        selector: Micro-task selector (default: the config's rule).
        record_frames: Record ``front`` camera frames of the first N episodes.
        progress: Show a progress bar.
    """
    from rmtl.envs.make import make_env
    from rmtl.rewards.vec_reward import one_hot
    from rmtl.train.build import make_selector

    selector = selector or make_selector(cfg)
    n_envs = max(1, min(n_envs, episodes))
    envs = [
        make_env(
            cameras=["front"] if (record_frames and j == 0) else [],
            resolution=160,
            visual_domain=cfg.env.visual_domain,
            phases=cfg.env.phases,
            max_episode_steps=cfg.env.max_episode_steps,
        )
        for j in range(n_envs)
    ]
    selector.reset(n_envs)
    next_ep = 0
    slot_ep = [-1] * n_envs  # episode index running in each env, -1 when done
    obs_list: list[dict | None] = [None] * n_envs
    stats: dict[int, dict] = {}
    phase_counts = np.zeros(3)
    frames: list = []
    new_ep = np.ones(n_envs, dtype=bool)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc="eval", unit="ep", leave=False)

    def start(j):
        nonlocal next_ep
        slot_ep[j] = next_ep if next_ep < episodes else -1
        if slot_ep[j] < 0:
            return
        obs_list[j], _ = envs[j].reset(seed=seed + next_ep, options={"difficulty": difficulty})
        stats[next_ep] = dict.fromkeys(("reached", "grasped", "lifted", "success"), False)
        stats[next_ep]["steps"] = 0
        new_ep[j] = True
        next_ep += 1

    for j in range(n_envs):
        start(j)
    try:
        while any(e >= 0 for e in slot_ep):
            active = [j for j in range(n_envs) if slot_ep[j] >= 0]
            states = np.stack([obs_list[j]["observation"] for j in active])
            # the rule is stateless; a stateful selector must key its state by position in this
            # batch, which stays fixed while all envs run (only the last wave shrinks it)
            phases = selector.select(states, new_ep[active])
            new_ep[active] = False
            batch = {k: np.stack([obs_list[j][k] for j in active]) for k in obs_list[active[0]]}
            if "phase" in batch:
                batch["phase"] = one_hot(phases, 3)
            np.add.at(phase_counts, phases, 1)
            actions, _ = model.predict(
                normalize_obs(batch, obs_rms, clip_obs), deterministic=deterministic
            )
            for a_i, j in enumerate(active):
                obs, _, term, trunc, info = envs[j].step(actions[a_i])
                s = stats[slot_ep[j]]
                s["steps"] += 1
                for k in ("reached", "grasped", "lifted", "success"):
                    s[k] = s[k] or bool(info[f"rmtl/{k}"])
                if record_frames and j == 0 and slot_ep[j] < record_frames:
                    frames.append(info["rmtl/frames"][0])
                obs_list[j] = obs
                if term or trunc:
                    if bar is not None:
                        bar.update(1)
                    start(j)
    finally:
        for e in envs:
            e.close()
        if bar is not None:
            bar.close()
    stats = [stats[i] for i in sorted(stats)]
    n = len(stats)
    k = sum(s["success"] for s in stats)
    steps_to_success = [s["steps"] for s in stats if s["success"]]
    result = EvalResult(
        episodes=n,
        success_rate=k / n,
        ci95=wilson_interval(k, n),
        reached_rate=float(np.mean([s["reached"] for s in stats])),
        grasped_rate=float(np.mean([s["grasped"] for s in stats])),
        lifted_rate=float(np.mean([s["lifted"] for s in stats])),
        mean_steps_to_success=float(np.mean(steps_to_success)) if steps_to_success else None,
        mean_episode_length=float(np.mean([s["steps"] for s in stats])),
        difficulty=difficulty,
        seed=seed,
        selector=type(selector).__name__,
        phase_share=(phase_counts / max(phase_counts.sum(), 1)).tolist(),
    )
    return result, frames


def eval_command(args) -> int:
    from rmtl.train.checkpoint import load_checkpoint_for_eval

    if args.episodes < 1:
        raise RmtlError("--episodes must be >= 1")
    if not 0.0 <= args.difficulty <= 1.0:
        raise RmtlError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    if args.n_envs < 1:
        raise RmtlError(f"--n-envs must be at least 1, got {args.n_envs}")
    if args.json_out:  # fail now, not after the whole evaluation ran
        parent = Path(args.json_out).expanduser().resolve().parent
        if not parent.is_dir():
            raise RmtlError(f"--json {args.json_out}: folder {parent} does not exist")
    cfg, model, obs_rms, ckpt = load_checkpoint_for_eval(
        Path(args.target), warn=lambda m: print(f"rmtl eval: {m}", file=sys.stderr)
    )
    result, frames = evaluate(
        model,
        cfg,
        obs_rms,
        episodes=args.episodes,
        seed=args.seed,
        difficulty=args.difficulty,
        n_envs=args.n_envs,
        deterministic=args.deterministic,
        record_frames=args.video,
        progress=True,
    )
    d = result.to_dict()
    d["checkpoint"] = str(ckpt)
    d["privileged_reward"] = cfg.privileged
    lo, hi = result.ci95
    label = " [PRIVILEGED reward]" if cfg.privileged else ""
    print(f"checkpoint {ckpt}{label}")
    print(
        f"success {result.success_rate:.3f} (95% CI {lo:.3f}-{hi:.3f}) over {result.episodes} "
        f"paired-seed episodes (seeds {args.seed}..{args.seed + result.episodes - 1}, d={args.difficulty})"
    )
    print(
        f"reached {result.reached_rate:.3f}  grasped {result.grasped_rate:.3f}  lifted "
        f"{result.lifted_rate:.3f}  mean steps to success {result.mean_steps_to_success}"
    )
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(d, indent=2))
        print(f"wrote {args.json_out}")
    if args.video and frames:
        import imageio.v2 as imageio

        out = Path(args.json_out or "eval").with_suffix(".gif")
        imageio.mimwrite(out, frames, duration=0.08, loop=0)
        print(f"wrote {out}")
    return 0
