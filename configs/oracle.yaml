# PRIVILEGED upper bound: banded per-micro-task geometric reward (approach [-1,-0.6], align
# [-0.6,-0.3], grasp [-0.3,0]) with the paper's rule, curriculum and PPO. No rendering, no VLM.
# It shows the RL machinery learns; it is not a VLM method.
extends: paper/stage1_rmtl.yaml
preset: oracle
privileged: true
reward:
  mode: oracle
render:
  resolution: 224
run:
  total_steps: 300000
  checkpoint_every: 50000
eval:
  every_steps: 20000
  episodes: 100
