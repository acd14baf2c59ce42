# PRIVILEGED surrogate VLM (embeddings from simulator state; no weights, no rendering) on the lift,
# learned by the off-policy worker of sac/oracle. Shaping `calibrated`, not the Stage-1 default
# `banded`: under SAC the banded staircase alone teaches the lift (its zero-signal control: 0.975
# at 30k env steps), while under calibrated the control stays at 0.005 and the surrogate reaches
# 0.725 (training seed 0, one run each; docs/results.md, "Learning from pixels with the
# off-policy worker"). Its numbers measure the machinery, never the VLM method's.
extends: ../surrogate.yaml
preset: sac/surrogate
shaping:
  mode: calibrated
ppo:
  lr_schedule: constant   # (the surrogate preset anneals PPO's rate; this worker is SAC)
worker:
  algo: sac
offpolicy:
  learning_rate: 1.0e-3
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  tau: 0.05
  gamma: 0.95
  gradient_steps: -1
  net_arch: [256, 256, 256]
run:
  total_steps: 150000
  checkpoint_every: 50000
  keep_checkpoints: 2     # each holds the replay buffer (0.57 kB per transition)
eval:
  every_steps: 10000
  episodes: 100
