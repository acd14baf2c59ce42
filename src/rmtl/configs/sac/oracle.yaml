# PRIVILEGED upper bound of the machinery with an off-policy worker: the oracle's banded
# per-micro-task geometric reward (no rendering, no VLM) on the lift, learned by Stable-Baselines3's
# SAC from a replay buffer (the RL Zoo's Fetch settings, without hindsight relabelling: a VLM's
# reward cannot be recomputed for another goal). The env stack -- micro-task one-hot, shaping,
# reverse curriculum, rule -- is Stage 1's. It is not a VLM method.
extends: ../paper/stage1_rmtl.yaml
preset: sac/oracle
privileged: true
reward:
  mode: oracle
render:
  resolution: 224
worker:
  algo: sac
offpolicy:
  learning_rate: 1.0e-3
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  tau: 0.05
  gamma: 0.95
  gradient_steps: -1      # one gradient step per transition collected
  net_arch: [256, 256, 256]
run:
  total_steps: 150000
  checkpoint_every: 50000
  keep_checkpoints: 2     # each holds the replay buffer (0.57 kB per transition)
eval:
  every_steps: 10000
  episodes: 100
