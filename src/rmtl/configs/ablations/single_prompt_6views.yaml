# Ablation: one global prompt ("a robot gripper lifting a red cube"), 6 views; all else as the paper.
extends: ../paper/stage1_rmtl.yaml
preset: ablations/single_prompt_6views
scorer:
  mode: single_prompt
env:
  phases: false           # one prompt, one task: the worker sees no micro-task one-hot
