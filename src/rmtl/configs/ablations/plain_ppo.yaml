# Ablation: the non-hierarchical PPO worker: micro-task VLM reward, but no phase one-hot input.
extends: ../paper/stage1_rmtl.yaml
preset: ablations/plain_ppo
env:
  phases: false
