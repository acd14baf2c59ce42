"""PPO's rollout buffer when the VLM scores in the background (``vlm.overlap: true``).

With overlapped scoring, :class:`~rmtl.rewards.vec_reward.VecRewardWrapper` returns placeholder
rewards of 0 at step time; SB3 adds its truncation bootstrap ``gamma * V(terminal_obs)`` to them
and stores them. Before returns and advantages are computed, this buffer drains the scorer and
adds each step's final reward to what it stored: ``float32(reward) + float32(0 + bootstrap)`` is
the same IEEE float32 sum as the synchronous path's ``reward + bootstrap`` (addition commutes;
adding 0 is exact), so the buffer ends bit-identical to a synchronous rollout's.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.buffers import DictRolloutBuffer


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


def attach(model, reward_wrapper) -> None:
    """Point ``model``'s rollout buffer (a :class:`DeferredRewardBuffer`) at the reward wrapper."""
    buf = model.rollout_buffer
    if not isinstance(buf, DeferredRewardBuffer):
        raise TypeError(
            "overlapped scoring needs PPO built with rollout_buffer_class=DeferredRewardBuffer"
        )
    buf.source = reward_wrapper
