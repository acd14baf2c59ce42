"""SB3 callbacks of an rmtl run: curriculum, metrics, evaluation, checkpoints, progress.

All of them read episode ends from ``locals["infos"]``/``["dones"]`` of PPO's rollout loop, so PPO
itself stays vanilla; what reads rewards listens to the reward wrapper instead
(``VecRewardWrapper.listeners``), which calls it once a step's reward is final (with overlapped
scoring, after the step). They share one :class:`RunState` (counters that go into checkpoints).
"""

from __future__ import annotations

import csv
import json
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from rmtl.envs.curriculum import Curriculum, sync_envs
from rmtl.run.logs import ParkedWatch, read_jsonl, say


def _plain(v):
    """JSON-safe scalar: numpy scalars to Python, non-finite floats to None."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


@dataclass
class RunState:
    """Trainer counters saved in every checkpoint."""

    episodes: int = 0
    successes: int = 0
    next_eval: int = 0
    next_checkpoint: int = 0
    resumes: int = 0
    # outcomes of the last 100 episodes, any stage (a deque here, a list in checkpoints)
    recent_success: deque = field(default_factory=lambda: deque(maxlen=100))
    elapsed_s: float = 0.0  # training wall time over all sessions of the run

    def __post_init__(self):
        self.recent_success = deque(self.recent_success, maxlen=100)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["recent_success"] = list(self.recent_success)
        return d


class CurriculumCallback(BaseCallback):
    """Feeds finished episodes to the shared curriculum; tells the envs when the stage changes."""

    def __init__(self, curriculum: Curriculum, run_state: RunState, on_advance=None):
        super().__init__()
        self.curriculum = curriculum
        self.run_state = run_state
        self.on_advance = on_advance

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if not done:
                continue
            ok = bool(info.get("rmtl/success", False))
            self.run_state.episodes += 1
            self.run_state.successes += ok
            self.run_state.recent_success.append(ok)
            stage = int(info.get("rmtl/curriculum_stage", self.curriculum.stage_index))
            if self.curriculum.record(ok, stage, env_steps=self.num_timesteps):
                sync_envs(self.training_env, self.curriculum)
                if self.on_advance is not None:
                    self.on_advance(self.curriculum, self.num_timesteps)
        return True

    @property
    def rolling_success(self) -> float:
        recent = self.run_state.recent_success
        return float(np.mean(recent)) if recent else float("nan")


# The metrics row's wall-clock columns: everything else in a row is a function of the seed and
# the config (two runs that trained alike agree in all but these).
TIMING_COLUMNS = frozenset(
    {"time_s", "steps_per_s", "rollout_s", "reward_s", "reward_wait_s", "render_cpu_s", "update_s"}
)


UPDATE_KEYS = ("approx_kl", "clip_fraction", "entropy_loss", "value_loss", "learning_rate")
"""The last PPO update's figures in each metrics row."""

OFFPOLICY_UPDATE_KEYS = ("actor_loss", "critic_loss", "ent_coef", "ent_coef_loss", "learning_rate")
"""The last SAC/TQC update's figures in each metrics row."""


class MetricsCallback(BaseCallback):
    """One row per PPO rollout (off-policy: per ``row_every`` env steps, a whole number of
    updates) to ``metrics.jsonl``/``metrics.csv`` and TensorBoard.

    Where the time goes: ``rollout_s`` (env stepping incl. rendering, plus reward), of which
    ``reward_s`` is the learner-side reward (VLM) time (with ``vlm.overlap``, on the scorer
    thread, of which the learner waited ``reward_wait_s``); ``update_s`` is the PPO update;
    ``render_cpu_s`` is the rendering time summed over env workers (they run in parallel).
    A worker that parks in one micro-task (:class:`~rmtl.run.logs.ParkedWatch`, over the rows of
    every session of the run) gets a one-line warning on stderr, once per parked stretch.
    """

    def __init__(
        self,
        run_dir: Path,
        reward_wrapper,
        curriculum_cb: CurriculumCallback,
        run_state,
        extra=None,
        update_keys: tuple[str, ...] = UPDATE_KEYS,
        row_every: int = 0,
    ):
        super().__init__()
        self.update_keys = update_keys
        self.row_every = row_every  # 0: a row per rollout (PPO)
        self._window_done = True
        self._update_acc = 0.0
        self._last_update: dict = {}
        self.extra = extra  # () -> dict of further columns (Stage 2's manager statistics)
        self.run_dir = Path(run_dir)
        self.reward = reward_wrapper
        self.curriculum_cb = curriculum_cb
        self.run_state = run_state
        self._csv_fields: list[str] | None = None
        self._t_start = time.perf_counter() - run_state.elapsed_s  # time_s spans resumes
        self._names = reward_wrapper.phaser.task.phase_names
        self.parked = ParkedWatch()
        # a resumed run's first row comes before its first update: its update figures are those
        # of the update before the checkpoint, the last row's (the logger starts empty)
        self._prev_update: dict = {}
        for row in read_jsonl(self.run_dir / "metrics.jsonl"):  # a resumed run's earlier rows
            self.parked.observe(row)
            self._prev_update = {k: row.get(k) for k in update_keys}
        self._reset_window()

    def _render_seconds(self) -> float:
        # one call per rollout into each env worker
        return float(sum(self.reward.venv.get_attr("render_seconds")))

    def _reset_window(self):
        self._t_rollout = time.perf_counter()
        self._steps0 = None
        self._phase0 = self.reward.phase_counts.copy()
        self._reward_s0 = self.reward.reward_seconds
        self._wait_s0 = self.reward.wait_seconds
        self._render_s0 = self._render_seconds()
        self._raw, self._rew, self._shaped, self._norm = [], [], [], []
        self._ep_success = []

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if hasattr(self, "_t_update"):
            self._update_acc += now - self._t_update  # the update(s) since the last rollout
            del self._t_update
        # the update just made (SB3 may dump -- and clear -- its logger before the row is due)
        last = self.model.logger.name_to_value
        for k in self.update_keys:
            if f"train/{k}" in last:
                self._last_update[k] = last[f"train/{k}"]
        if not self._window_done:  # off-policy: this row's window goes on
            return
        self._update_s, self._update_acc = self._update_acc, 0.0
        self._window_done = False
        self._reset_window()
        self._steps0 = self.num_timesteps

    def _on_training_start(self) -> None:
        self.reward.listeners.append(self._on_final)

    def _on_training_end(self) -> None:
        if self._on_final in self.reward.listeners:
            self.reward.listeners.remove(self._on_final)

    def _on_final(self, rewards, dones, infos) -> None:
        """A step's final rewards (the reward wrapper calls it, in step order; with overlapped
        scoring after the step itself)."""
        for info in infos:
            self._raw.append(info.get("rmtl/raw_reward", np.nan))
            self._rew.append(info.get("rmtl/reward", np.nan))
            sh = info.get("rmtl/shaping")
            if sh:
                self._shaped.append(sh["shaped"])
                self._norm.append(sh["normalised"])

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done:
                self._ep_success.append(bool(info.get("rmtl/success", False)))
        return True

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        steps = self.num_timesteps - (self._steps0 or 0)
        if self.row_every and steps < self.row_every:
            self._t_update = time.perf_counter()
            return
        self._window_done = True
        # the row covers every step up to now (PPO's buffer drained the scorer before this; an
        # off-policy row ends between updates, with scores maybe still in flight)
        self.reward.drain()
        rollout_s = now - self._t_rollout
        phases = self.reward.phase_counts - self._phase0
        share = phases / max(phases.sum(), 1)
        cur = self.curriculum_cb.curriculum
        last = self.model.logger.name_to_value  # values of the previous update
        fwd = [s for s in self.reward.pop_switches() if s[1] > s[0]]
        row = {
            "env_steps": int(self.num_timesteps),
            "time_s": round(now - self._t_start, 2),  # incl. earlier sessions of a resumed run
            "steps_per_s": round(steps / rollout_s, 1) if rollout_s > 0 else None,
            "rollout_s": round(rollout_s, 3),
            "reward_s": round(self.reward.reward_seconds - self._reward_s0, 3),
            # overlapped scoring: the part of reward_s the learner waited for (the rest ran
            # while the envs stepped); synchronous: 0 (all of reward_s is in rollout_s)
            "reward_wait_s": round(self.reward.wait_seconds - self._wait_s0, 3),
            "render_cpu_s": round(self._render_seconds() - self._render_s0, 3),
            "update_s": round(getattr(self, "_update_s", float("nan")), 3),
            "episodes": self.run_state.episodes,
            "rollout_success": float(np.mean(self._ep_success)) if self._ep_success else None,
            "rolling_success_100": self.curriculum_cb.rolling_success,
            "curriculum_stage": cur.stage_index,
            "curriculum_rolling_success": cur.rolling_success,
            **{f"share_{name}": float(share[k]) for k, name in enumerate(self._names)},
            "raw_reward_mean": float(np.nanmean(self._raw)) if self._raw else None,
            "reward_mean": float(np.nanmean(self._rew)) if self._rew else None,
            "shaped_mean": float(np.mean(self._shaped)) if self._shaped else None,
            "normalised_mean": float(np.mean(self._norm)) if self._norm else None,
            "nonfinite_rewards": int(self.reward.nonfinite_count),
            # reward change on the step the active micro-task advances (a negative value is the
            # cliff that makes a worker flee the next micro-task)
            "forward_switches": len(fwd),
            "switch_raw_delta": float(np.mean([s[2] for s in fwd])) if fwd else None,
            "switch_reward_delta": float(np.mean([s[3] for s in fwd])) if fwd else None,
            **{
                k: last.get(f"train/{k}", self._last_update.get(k, self._prev_update.get(k)))
                for k in self.update_keys
            },
        }
        calib = getattr(self.reward.shaper, "calibration", None)
        if calib is not None:  # per-micro-task bounds and offsets of the calibrated shaping
            # a single prompt's one calibration is logged under the first micro-task's name
            row.update(calib.summary(self._names))
        if self.extra is not None:
            row.update(self.extra())
        row = {k: _plain(v) for k, v in row.items()}
        self.run_state.elapsed_s = now - self._t_start
        self.write_row(row)
        if self.parked.observe(row):
            say(f"rmtl: {self.parked.message()}")
        for k, v in row.items():
            if isinstance(v, (int, float)) and k != "env_steps":
                self.logger.record(f"rmtl/{k}", v)
        if self.row_every:  # off-policy: SB3 dumps on episode counts; a row's figures go now
            self.logger.dump(self.num_timesteps)
        self._t_update = time.perf_counter()
        self.last_row = row

    def write_row(self, row: dict) -> None:
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        path = self.run_dir / "metrics.csv"
        new = not path.exists()
        if self._csv_fields is None:
            self._csv_fields = list(row)
        with open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self._csv_fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)


class PeriodicCallback(BaseCallback):
    """Calls ``fn(num_timesteps)`` once ``run_state.<attr>`` env steps are reached.

    It fires at the *start* of a rollout, i.e. after PPO has trained on everything counted in
    ``num_timesteps``: a checkpoint then holds weights that match its step count, and an
    evaluation sees the updated policy.
    """

    def __init__(self, every: int, run_state: RunState, attr: str, fn):
        super().__init__()
        self.every, self.run_state, self.attr, self.fn = every, run_state, attr, fn

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        step = self.model.num_timesteps  # on_step's copy is only refreshed on steps
        if self.every <= 0 or step < getattr(self.run_state, self.attr):
            return
        self.fn(step)
        setattr(self.run_state, self.attr, (step // self.every + 1) * self.every)


class StopCallback(BaseCallback):
    """Ends ``learn`` cleanly after the current step when ``flag()`` becomes true (signals)."""

    def __init__(self, flag):
        super().__init__()
        self.flag = flag

    def _on_step(self) -> bool:
        return not self.flag()


class ProgressCallback(BaseCallback):
    """A live bar: env steps of total, steps/s, curriculum stage, rolling success, ETA."""

    def __init__(self, total: int, curriculum_cb: CurriculumCallback, desc: str = "train"):
        super().__init__()
        self.total, self.curriculum_cb, self.desc = total, curriculum_cb, desc
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        from rmtl.run.logs import bar_interval

        self.bar = tqdm(
            total=self.total,
            initial=self.num_timesteps,
            desc=self.desc,
            unit="step",
            dynamic_ncols=True,
            smoothing=0.05,
            mininterval=bar_interval(),
        )

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.num_timesteps - self.bar.n)
        return True

    def _on_rollout_end(self) -> None:
        if self.bar is None:
            return
        cur = self.curriculum_cb.curriculum
        rs = self.curriculum_cb.rolling_success
        self.bar.set_postfix_str(
            f"stage {cur.stage_index + 1}/{len(cur.stages)} success {rs:.2f}", refresh=False
        )

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
