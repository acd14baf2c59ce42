# Offline smoke run of the full RMTL pipeline on 2 CPU cores in 3.5-7 minutes: rendering of all
# six views, VLM scoring with a RANDOM-WEIGHT PE-Core-T-16-384 at 64 px (the reward is therefore
# meaningless), shaping, curriculum, the rule, PPO, evaluation and checkpoints.
extends: paper/stage1_rmtl.yaml
preset: smoke
env:
  n_envs: 4
vlm:
  model: PE-Core-T-16-384
  pretrained: null
  device: cpu
  image_size: 64
ppo:
  device: cpu
  batch_size: 32          # a factor of n_steps x n_envs = 160
eval:
  every_steps: 2000
  episodes: 8
  n_envs: 4
run:
  total_steps: 6000
  checkpoint_every: 2000
