"""Paired-seed evaluation of a worker with a micro-task selector.

Episode ``i`` is reset with seed ``seed + i`` and a fixed difficulty, so every policy evaluated
on the same seeds starts from the same initial states (paired comparisons). Success is geometric
(the env's criterion), so evaluation needs neither rendering nor the VLM. Observations are
normalised with the *checkpoint's* VecNormalize statistics, frozen.
"""

from __future__ import annotations

import math
from copy import deepcopy
from dataclasses import asdict, dataclass, field

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from rmtl.errors import RmtlError


@dataclass
class EvalResult:
    episodes: int
    success_rate: float
    ci95: tuple[float, float]
    outcome_rates: dict[str, float]
    """Per outcome key of the task (lift: reached, grasped, lifted): share of episodes in which
    it was ever true."""
    mean_steps_to_success: float | None
    mean_episode_length: float
    difficulty: float
    seed: int
    selector: str
    phase_share: list[float]
    agreement: float | None = None
    """Share of decision states where the selector's choice equals the rule's label."""
    decisions: int = 0
    episode_success: list[bool] = field(default_factory=list, repr=False)
    """Per episode (in seed order): succeeded. Not written to eval files (breakdowns use it)."""

    def to_dict(self) -> dict:
        """Flat: each outcome as ``<key>_rate`` after ``ci95`` (the keys earlier files have)."""
        d = asdict(self)
        rates = d.pop("outcome_rates")
        d.pop("episode_success")
        out = {}
        for k, v in d.items():
            out[k] = list(self.ci95) if k == "ci95" else v
            if k == "ci95":
                out.update({f"{name}_rate": r for name, r in rates.items()})
        return out

    def rate(self, key: str) -> float:
        return self.outcome_rates[key]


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


class PairedSeedVecEnv(DummyVecEnv):
    """Envs in this process whose resets follow the paired-seed schedule.

    Episode ``i`` (in order of starting) is reset with seed ``seed + i`` and difficulty
    ``difficulty``; ``info["rmtl/episode"]`` names the episode a step belongs to (``-1`` once all
    ``episodes`` have started: such an env keeps stepping, so the batch -- and a stateful
    selector's per-env state -- never shrinks or shifts).
    """

    def __init__(self, env_fns, seed: int, episodes: int, difficulty: float | None):
        super().__init__(env_fns)
        self.first_seed = int(seed)
        self.episodes = int(episodes)
        # None: each env draws d from its own difficulty range
        self.difficulty = None if difficulty is None else float(difficulty)
        self.next_ep = 0
        self.slot_ep = [-1] * self.num_envs

    def _start(self, i: int):
        ep = self.next_ep
        self.next_ep += 1
        self.slot_ep[i] = ep if ep < self.episodes else -1
        opts = None if self.difficulty is None else {"difficulty": self.difficulty}
        obs, self.reset_infos[i] = self.envs[i].reset(seed=self.first_seed + ep, options=opts)
        return obs

    def reset(self):
        self.next_ep = 0
        for i in range(self.num_envs):
            self._save_obs(i, self._start(i))
        return self._obs_from_buf()

    def step_wait(self):
        for i in range(self.num_envs):
            obs, self.buf_rews[i], term, trunc, info = self.envs[i].step(self.actions[i])
            self.buf_dones[i] = term or trunc
            info["TimeLimit.truncated"] = trunc and not term
            info["rmtl/episode"] = self.slot_ep[i]
            if self.buf_dones[i]:
                info["terminal_observation"] = obs
                obs = self._start(i)
            self.buf_infos[i] = info
            self._save_obs(i, obs)
        return (
            self._obs_from_buf(),
            np.copy(self.buf_rews),
            np.copy(self.buf_dones),
            deepcopy(self.buf_infos),
        )


def eval_stack(
    cfg, selector, obs_rms, clip_obs, seed, episodes, difficulty, n_envs, record, d_range=(1, 1)
):
    """``PairedSeedVecEnv -> VecPhaseWrapper -> VecNormalize(frozen)``: the training stack's
    micro-task owner and normaliser, with paired-seed resets and no reward (``difficulty`` None:
    start states drawn from ``d_range``)."""
    from rmtl.envs.make import make_env
    from rmtl.phases.vec_phase import VecPhaseWrapper

    task = cfg.task_spec

    def fn(j):
        return lambda: make_env(
            task,
            cameras=[cfg.render.views[0] if "front" not in task.cameras else "front"]
            if (record and j == 0)
            else [],
            resolution=160,
            visual_domain=cfg.env.visual_domain,
            phases=cfg.env.phases,
            max_episode_steps=cfg.env.max_episode_steps,
            difficulty_range=tuple(d_range),
        )

    base = PairedSeedVecEnv([fn(j) for j in range(n_envs)], seed, episodes, difficulty)
    phaser = VecPhaseWrapper(base, selector, cfg.selector.bins, task=task)
    return frozen_normalizer(phaser, obs_rms, clip_obs), phaser


def frozen_normalizer(venv, obs_rms: dict | None, clip_obs: float):
    """``venv`` under a ``VecNormalize`` holding a checkpoint's statistics, never updated (the
    actor was trained on them); ``venv`` itself when the run normalised nothing."""
    from stable_baselines3.common.vec_env import VecNormalize

    if obs_rms is None:
        return venv
    norm = VecNormalize(
        venv,
        training=False,
        norm_obs=True,
        norm_reward=False,
        norm_obs_keys=list(obs_rms),
        clip_obs=clip_obs,
    )
    norm.obs_rms = dict(obs_rms)
    return norm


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
    on_step=None,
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
        selector: Micro-task selector (default: the config's rule). A learned manager is put in
            evaluation mode (greedy) for the run and restored afterwards.
        record_frames: Record ``front`` camera frames (or the first configured view's, where the
            task has no ``front``) of the first N episodes.
        progress: Show a progress bar.
        on_step: Called as ``on_step(episode, info)`` on every step of an evaluation episode
            (in step order), for breakdowns that read the task's outcome values.
    """
    from rmtl.run.build import make_selector

    selector = selector or make_selector(cfg)
    was_training = getattr(selector, "training", None)
    if was_training is not None:
        selector.training = False
    n_envs = max(1, min(n_envs, episodes))
    venv, _ = eval_stack(
        cfg, selector, obs_rms, clip_obs, seed, episodes, difficulty, n_envs, record_frames
    )
    k_phases = int(selector.n_phases)
    flags = (*cfg.task_spec.outcome_keys, "success")
    stats: dict[int, dict] = {}
    phase_counts = np.zeros(k_phases)
    decisions = agree = 0
    frames: list = []
    finished = 0
    bar = None
    if progress:
        from tqdm import tqdm

        from rmtl.run.logs import bar_interval

        bar = tqdm(total=episodes, desc="eval", unit="ep", leave=False, mininterval=bar_interval())
    try:
        obs = venv.reset()
        while finished < episodes:
            actions, _ = model.predict(obs, deterministic=deterministic)
            obs, _, dones, infos = venv.step(actions)
            for j, info in enumerate(infos):
                ep = info["rmtl/episode"]
                if ep < 0:
                    continue
                s = stats.setdefault(ep, dict.fromkeys(flags, False))
                s["steps"] = s.get("steps", 0) + 1
                if on_step is not None:
                    on_step(ep, info)
                for k in flags:
                    s[k] = s[k] or bool(info[f"rmtl/{k}"])
                phase_counts[info["rmtl/phase"]] += 1
                if info["rmtl/decision"]:
                    decisions += 1
                    agree += info["rmtl/phase"] == info["rmtl/rule_phase"]
                if record_frames and j == 0 and ep < record_frames:
                    frames.append(info["rmtl/frames"][0])
                if dones[j]:
                    finished += 1
                    if bar is not None:
                        bar.update(1)
    finally:
        venv.close()
        if bar is not None:
            bar.close()
        if was_training is not None:
            selector.training = was_training
    stats = [stats[i] for i in sorted(stats)]
    n = len(stats)
    k = sum(s["success"] for s in stats)
    steps_to_success = [s["steps"] for s in stats if s["success"]]
    result = EvalResult(
        episodes=n,
        success_rate=k / n,
        ci95=wilson_interval(k, n),
        outcome_rates={
            k: float(np.mean([s[k] for s in stats])) for k in cfg.task_spec.outcome_keys
        },
        mean_steps_to_success=float(np.mean(steps_to_success)) if steps_to_success else None,
        mean_episode_length=float(np.mean([s["steps"] for s in stats])),
        difficulty=difficulty,
        seed=seed,
        selector=type(selector).__name__,
        phase_share=(phase_counts / max(phase_counts.sum(), 1)).tolist(),
        agreement=agree / decisions if decisions else None,
        decisions=decisions,
        episode_success=[bool(s["success"]) for s in stats],
    )
    return result, frames


def pick_selector(cfg, ckpt, which: str):
    """``run``: the run's own selector (a Stage-2 run's manager); ``rule``: the task's rule."""
    from rmtl.phases.rule import RuleSelector
    from rmtl.run.checkpoint import load_selector

    if which == "rule":
        return RuleSelector(cfg.task_spec, cfg.selector.bins)
    if which == "manager" and cfg.selector.kind != "manager":
        raise RmtlError(f"--selector manager: {ckpt} is a {cfg.selector.kind}-selector run")
    return load_selector(cfg, ckpt)
