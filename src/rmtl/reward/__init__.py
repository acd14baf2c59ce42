"""The micro-task VLM reward outside rmtl's training loop.

* :class:`RewardModel` -- frames (one or several views) -> raw score, progress in [0, 1] and an
  offline reward, in LeRobot's ``(B, T)`` shapes; :meth:`RewardModel.from_pretrained` loads an
  open_clip model, a distilled student folder, or the PRIVILEGED state surrogate (tests).
* :class:`MicroTaskReward` -- a Gymnasium wrapper that rewards any rendering env with it (the
  micro-task picked by a callable on the observation, a fixed index, or :func:`rule`);
  :class:`VecMicroTaskReward` (+ :class:`RenderInStep` on each sub-env) does the same on an SB3
  vec env in one batched pass.

``docs/reward_api.md`` has the walk-through; ``docs/examples/pusher_sb3.py`` trains SB3's PPO
on Gymnasium's ``Pusher-v5`` with it.
"""

from rmtl.reward.model import SURROGATE, RewardModel
from rmtl.reward.wrapper import MicroTaskReward, RenderInStep, VecMicroTaskReward, rule

__all__ = [
    "SURROGATE",
    "MicroTaskReward",
    "RenderInStep",
    "RewardModel",
    "VecMicroTaskReward",
    "rule",
]
