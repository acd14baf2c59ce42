# PRIVILEGED upper bound: banded per-micro-task geometric reward (approach [-1,-0.6], align
# [-0.6,-0.3], grasp [-0.3,0]) with the paper's rule, curriculum and PPO. No rendering, no VLM.
# It shows the RL machinery learns; it is not a VLM method.
extends: paper/stage1_rmtl.yaml
preset: oracle
privileged: true
reward:
  mode: oracle
ppo:
  # Not the paper's constant rate: with it this preset peaked at 95% success (200k steps) and slid
  # to 81% by 300k as approx-KL rose to 0.34 and the clip fraction to 0.67; annealing held 98%
  # (docs/results.md). The paper presets keep the constant rate.
  lr_schedule: linear
render:
  resolution: 224
run:
  total_steps: 300000
  checkpoint_every: 50000
eval:
  every_steps: 20000
  episodes: 100
