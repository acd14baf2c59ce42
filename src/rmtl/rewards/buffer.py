"""The workers' buffers when the VLM scores in the background (``vlm.overlap: true``).

With overlapped scoring, :class:`~rmtl.rewards.vec_reward.VecRewardWrapper` returns placeholder
rewards of 0 at step time; SB3 adds its truncation bootstrap ``gamma * V(terminal_obs)`` to them
and stores them. Before returns and advantages are computed, this buffer drains the scorer and
adds each step's final reward to what it stored: ``float32(reward) + float32(0 + bootstrap)`` is
the same IEEE float32 sum as the synchronous path's ``reward + bootstrap`` (addition commutes;
adding 0 is exact), so the buffer ends bit-identical to a synchronous rollout's.

An off-policy worker (SAC/TQC) reads its replay buffer before every update, not once per rollout:
:class:`DeferredReplayBuffer` makes every stored reward final before each ``sample`` -- a
transition is never drawn for a gradient step while its reward is a placeholder. Off-policy SB3
adds no bootstrap to the stored reward (timeouts are a separate column), so the final reward
replaces the placeholder 0 (the same float32 as the synchronous path's). The scorer still runs
beside the envs within the ``offpolicy.train_freq`` steps between updates.

With ``offpolicy.replay_reward: relevel`` the buffer also keeps, per transition, what re-levels
its reward (:data:`~rmtl.rewards.shaping.RELEVEL_COLUMNS`, 26 bytes) and, before the first sample
after new transitions came in, re-levels every stored reward under the shaping's calibration of
now (:func:`~rmtl.rewards.shaping.relevel`); ``stored`` (the default) keeps each reward as it was
shaped at step time.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.buffers import DictReplayBuffer, DictRolloutBuffer


class DeferredRewardBuffer(DictRolloutBuffer):
    """A :class:`DictRolloutBuffer` whose rewards are made final before returns are computed.

    ``source`` (the reward wrapper) is set after PPO builds the buffer: :func:`attach`.
    """

    source = None

    def reset(self) -> None:
        super().reset()
        self._step_ids = np.full(self.buffer_size, -1, dtype=np.int64)

    def add(self, *args, **kwargs) -> None:
        if self.source is not None and self.source.overlapped:
            self._step_ids[self.pos] = self.source.step_id  # the step env.step just returned
        super().add(*args, **kwargs)

    def finalize_rewards(self) -> None:
        """Add the final rewards of every stored step (idempotent: each is added once)."""
        n = self.buffer_size if self.full else self.pos
        ids = self._step_ids[:n]
        todo = np.flatnonzero(ids >= 0)
        if self.source is None or not len(todo):
            return
        final = self.source.final_rewards(ids[todo]).astype(np.float32)
        self.rewards[todo] = final + self.rewards[todo]
        self._step_ids[todo] = -1

    def compute_returns_and_advantage(self, last_values, dones) -> None:
        self.finalize_rewards()
        super().compute_returns_and_advantage(last_values, dones)


class DeferredReplayBuffer(DictReplayBuffer):
    """A :class:`DictReplayBuffer` whose pending rewards are made final before every sample.

    ``source`` (the reward wrapper) is set after the model builds the buffer: :func:`attach`.
    """

    source = None
    relevel_source = None  # replay_reward=relevel: the reward wrapper whose shaper re-levels

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._pending: list[tuple[int, int]] = []  # (buffer row, step id) not yet final
        self._records: list[tuple[int, list]] = []  # relevel: (row, infos) not yet recorded
        self._stale = False  # relevel: rows came in since the last re-levelling
        self.columns: dict[str, np.ndarray] = {}  # relevel: RELEVEL_COLUMNS, saved with the rows

    def keep_relevel_records(self, reward_wrapper) -> None:
        """``replay_reward: relevel``: keep what re-levels each row, from ``reward_wrapper``'s
        shaping terms, and re-level every stored reward before the first sample after new rows."""
        from rmtl.rewards.shaping import RELEVEL_COLUMNS

        self.relevel_source = reward_wrapper
        shape = (self.buffer_size, self.n_envs)
        dtypes = {"phase": np.int16, "score": np.float64}
        self.columns = {
            c: np.zeros(shape, dtype=dtypes.get(c, np.float32)) for c in RELEVEL_COLUMNS
        }

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if self.source is not None and self.source.overlapped:
            self._pending.append((self.pos, self.source.step_id))
        if self.relevel_source is not None:
            # (overlapped: the infos get their shaping terms when the step's score is final)
            self._records.append((self.pos, infos))
            self._stale = True
        super().add(obs, next_obs, action, reward, done, infos)

    def finalize_rewards(self) -> None:
        """Write the final reward of every pending row (each once), and (relevel) its record."""
        if self.source is not None and self._pending:
            rows = np.array([r for r, _ in self._pending], dtype=np.int64)
            final = self.source.final_rewards([s for _, s in self._pending]).astype(np.float32)
            self.rewards[rows] = final
            self._pending.clear()
        if self._records:
            self._record()

    def _record(self) -> None:
        from rmtl.rewards.shaping import RELEVEL_COLUMNS, relevel_record, shaping_phases

        src = self.relevel_source
        cfg, bonus = src.shaper.cfg, src.success_bonus
        cols = self.columns
        for row, infos in self._records:
            for j, info in enumerate(infos):
                phase = int(shaping_phases(info["rmtl/phase"], src.single_prompt))
                ok = bonus * float(bool(info.get("rmtl/success", False)))
                rec = relevel_record(info["rmtl/shaping"], phase, ok, cfg)
                for name, v in zip(RELEVEL_COLUMNS, rec):  # all but "given"
                    cols[name][row, j] = v
                cols["given"][row, j] = self.rewards[row, j]
        self._records.clear()

    def relevel(self) -> None:
        """Every stored reward under the shaping's calibration of now (relevel)."""
        from rmtl.rewards.shaping import relevel

        self.finalize_rewards()
        n = self.size()
        if not n:
            return
        shaper = self.relevel_source.shaper
        cols = {k: v[:n] for k, v in self.columns.items()}
        banded = shaper.cfg.mode == "banded"
        self.rewards[:n] = relevel(cols, shaper.calibration, banded, shaper.cfg)
        self._stale = False

    def relevel_shift(self) -> float | None:
        """Mean |reward now - reward as given| over the stored rows (relevel), None if none."""
        n = self.size()
        if self.relevel_source is None or not n:
            return None
        return float(np.mean(np.abs(self.rewards[:n] - self.columns["given"][:n])))

    def sample(self, *args, **kwargs):
        self.finalize_rewards()
        if self.relevel_source is not None and self._stale:
            self.relevel()
        return super().sample(*args, **kwargs)


def attach(model, reward_wrapper) -> None:
    """Point ``model``'s rollout or replay buffer (a deferred one) at the reward wrapper."""
    buf = getattr(model, "rollout_buffer", None)
    if buf is None:
        buf = getattr(model, "replay_buffer", None)
    if not isinstance(buf, (DeferredRewardBuffer, DeferredReplayBuffer)):
        raise TypeError(
            "overlapped scoring needs the worker built with a deferred buffer "
            "(DeferredRewardBuffer for PPO, DeferredReplayBuffer off-policy)"
        )
    buf.source = reward_wrapper
