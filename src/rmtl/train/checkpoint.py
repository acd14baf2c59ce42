"""Checkpoints: everything a run needs to continue exactly, written atomically.

``RUN_DIR/checkpoints/step_000012345/``:

* ``model.zip`` -- SB3 PPO: policy, value net, optimizer state, ``num_timesteps``;
* ``vecnormalize.pkl`` -- the observation normaliser's running statistics (also used by eval);
* ``state.json`` -- curriculum state, reward-wrapper counters (per-micro-task step counts,
  non-finite count), selector state, trainer counters (episodes, next eval/checkpoint step,
  resumes);
* ``rng.pkl`` -- python, numpy and torch RNG states of the learner;
* ``episodes.pkl`` -- the episodes in flight: every env's simulation state, step counter and RNG,
  the reward wrapper's per-env state (active micro-task, shaping state), VecMonitor's running
  episode returns, and PPO's last observation / episode-start flags.

A checkpoint is written into ``.tmp-step_...`` and renamed when complete, so a run killed while
saving leaves the previous checkpoint as the latest one.

A resume therefore continues the very episodes that were running: training after a resume is the
same as training straight through (tested to the last policy parameter).
"""

from __future__ import annotations

import json
import pickle
import random
import shutil
from pathlib import Path

import numpy as np
import torch

from rmtl.errors import RmtlError

CKPT_DIR = "checkpoints"


def checkpoint_name(step: int) -> str:
    return f"step_{step:09d}"


def list_checkpoints(run_dir: Path) -> list[Path]:
    d = Path(run_dir) / CKPT_DIR
    if not d.is_dir():
        return []
    return sorted(
        p for p in d.iterdir() if p.name.startswith("step_") and (p / "state.json").is_file()
    )


def latest_checkpoint(run_dir: Path) -> Path | None:
    ckpts = list_checkpoints(run_dir)
    return ckpts[-1] if ckpts else None


def rng_state() -> dict:
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 - SB3 and user code use the global RNG
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def save_checkpoint(
    run_dir: Path, step: int, model, normalize, state: dict, keep: int, episodes=None
) -> Path:
    """Write one checkpoint atomically and prune older periodic ones (keeping ``keep``).

    ``episodes`` (pickled to ``episodes.pkl``) is the state of the episodes in flight.
    """
    root = Path(run_dir) / CKPT_DIR
    root.mkdir(parents=True, exist_ok=True)
    final = root / checkpoint_name(step)
    tmp = root / f".tmp-{checkpoint_name(step)}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    if normalize is not None:
        normalize.save(str(tmp / "vecnormalize.pkl"))
    with open(tmp / "rng.pkl", "wb") as f:
        pickle.dump(rng_state(), f)
    if episodes is not None:
        with open(tmp / "episodes.pkl", "wb") as f:
            pickle.dump(episodes, f)
    (tmp / "state.json").write_text(json.dumps(state, indent=1))
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    for old in list_checkpoints(run_dir)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def read_state(ckpt: Path) -> dict:
    return json.loads((Path(ckpt) / "state.json").read_text())


def read_rng(ckpt: Path) -> dict:
    with open(Path(ckpt) / "rng.pkl", "rb") as f:
        return pickle.load(f)


def read_episodes(ckpt: Path):
    path = Path(ckpt) / "episodes.pkl"
    if not path.is_file():
        return None
    with open(path, "rb") as f:
        return pickle.load(f)


def resolve_checkpoint(target: Path) -> tuple[Path, Path]:
    """(run_dir, checkpoint) from a run directory or a checkpoint folder."""
    target = Path(target)
    if (target / "state.json").is_file() and (target / "model.zip").is_file():
        return target.parent.parent, target
    if (target / "config.yaml").is_file():
        ckpt = latest_checkpoint(target)
        if ckpt is None:
            raise RmtlError(f"{target}: this run has no checkpoint yet")
        return target, ckpt
    raise RmtlError(
        f"{target}: neither a run directory (config.yaml) nor a checkpoint (state.json)"
    )


def load_obs_rms(ckpt: Path):
    path = Path(ckpt) / "vecnormalize.pkl"
    if not path.is_file():
        return None, 10.0
    with open(path, "rb") as f:
        vn = pickle.load(f)
    return vn.obs_rms, float(vn.clip_obs)


def load_checkpoint_for_eval(target: Path):
    """Config, PPO model, normaliser statistics and checkpoint path of a run or checkpoint."""
    from stable_baselines3 import PPO

    from rmtl.config.load import config_from_dict, read_yaml_with_extends

    run_dir, ckpt = resolve_checkpoint(target)
    cfg = config_from_dict(read_yaml_with_extends(run_dir / "config.yaml"))
    model = PPO.load(ckpt / "model.zip", device="cpu")
    obs_rms, _clip = load_obs_rms(ckpt)
    return cfg, model, obs_rms, ckpt
