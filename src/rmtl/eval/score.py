"""``rmtl score``: the VLM reward along one scripted expert episode of the task, through the
training reward path.

The episode runs in a one-env vec env under the same :class:`VecRewardWrapper` training uses, so
the plotted scores, shaping terms and micro-task switches are exactly what PPO would receive.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rmtl.errors import RmtlError
from rmtl.eval.plots import legend_outside


def run_scored_episode(cfg, seed: int, difficulty: float, embedder=None) -> dict:
    """Roll out the task's scripted expert once; return per-step series (lists) for plotting."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rmtl.envs.make import make_env
    from rmtl.rewards.terms import StepBatch, gather_facts
    from rmtl.rewards.vec_reward import VecRewardWrapper
    from rmtl.run.build import (
        env_kwargs,
        make_embedder,
        make_reward_model,
        make_selector,
        make_term,
        render_resolution,
    )

    if cfg.reward.mode != "vlm":
        raise RmtlError(
            f"rmtl score plots the VLM reward; this config has reward.mode={cfg.reward.mode}"
        )
    embedder = embedder or make_embedder(cfg)
    term = make_term(cfg, make_reward_model(cfg, embedder))
    kwargs = env_kwargs(cfg, render_resolution(cfg, embedder), True, (difficulty, difficulty))
    venv = DummyVecEnv([lambda: make_env(**kwargs)])
    venv.seed(seed)
    wrapper = VecRewardWrapper(
        venv, term, make_selector(cfg), cfg.shaping, cfg.reward.success_bonus
    )
    obs = wrapper.reset()
    task = cfg.task_spec
    picker = task.make_expert("expert")
    series: dict[str, list] = {
        k: []
        for k in (
            "per_view",
            "raw",
            "shaped",
            "reward",
            "phase",
            "dense",
            "script_phase",
            "success",
        )
    }
    try:
        for _ in range(cfg.env.max_episode_steps):
            action = picker({k: v[0] for k, v in obs.items()})
            obs, rew, dones, infos = wrapper.step(action[None])
            info = infos[0]
            state = task.state_of(
                info["terminal_observation"] if dones[0] else {k: v[0] for k, v in obs.items()}
            )
            one = StepBatch(
                state[None], np.zeros(1, np.int64), None, gather_facts(task.facts, [info])
            )
            series["per_view"].append(np.asarray(info["rmtl/per_view"]).tolist())
            series["raw"].append(info["rmtl/raw_reward"])
            series["shaped"].append(info["rmtl/shaping"]["shaped"])
            series["reward"].append(float(rew[0]))
            series["phase"].append(info["rmtl/phase"])
            series["dense"].append(-float(task.dense(one)[0]))
            series["script_phase"].append(picker.phase)
            series["success"].append(bool(info["rmtl/success"]))
            if dones[0]:
                break
    finally:
        wrapper.close()
    series["views"] = list(cfg.render.views)
    series["phase_names"] = list(task.phase_names)
    series["colours"] = list(task.colours)
    series["dense_text"] = task.dense_text
    series["model"] = cfg.vlm.model
    series["pretrained"] = cfg.vlm.pretrained
    return series


def plot_scored_episode(series: dict, out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    PHASE_COLOURS = series["colours"]
    t = np.arange(1, len(series["raw"]) + 1)
    per_view = np.array(series["per_view"])
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)

    def bands(ax):
        for i, p in enumerate(series["phase"]):
            ax.axvspan(t[i] - 0.5, t[i] + 0.5, color=PHASE_COLOURS[p], lw=0)

    ax = axes[0]
    bands(ax)
    for v, name in enumerate(series["views"]):
        ax.plot(t, per_view[:, v], lw=1, alpha=0.8, label=name)
    ax.plot(t, series["raw"], "k", lw=2.2, label="mean (raw reward)")
    ax.set_ylabel("per-view VLM score")
    legend_outside(ax, fontsize=7)
    ax = axes[1]
    bands(ax)
    ax.plot(t, series["shaped"], "C3", lw=2, label="shaped")
    ax.plot(t, series["reward"], "C3--", lw=1, label="shaped + success bonus")
    ax.set_ylabel("reward")
    legend_outside(ax, fontsize=8)
    ax = axes[2]
    bands(ax)
    ax.plot(t, series["dense"], "C2", lw=2, label=f"dense reference {series['dense_text']}")
    ax.set_ylabel("metres")
    ax.set_xlabel(
        "env step (background: the rule's micro-task; one prompt scores every step)"
        if series.get("single_prompt")
        else "env step (background: active micro-task)"
    )
    # one prompt scores every step of a single-prompt reward: the background is then the
    # rule's micro-task, drawn for reference (the prompt does not change with it)
    who = "the rule's micro-task" if series.get("single_prompt") else "active"
    handles = [
        matplotlib.patches.Patch(color=PHASE_COLOURS[i], label=f"{who}: {n}")
        for i, n in enumerate(series["phase_names"])
    ]
    legend_outside(ax, handles=[*ax.get_legend_handles_labels()[0], *handles], fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
