# Ablation: one global prompt, the single wide_view camera.
extends: ../paper/stage1_rmtl.yaml
preset: ablations/single_prompt_wide_view
scorer:
  mode: single_prompt
env:
  phases: false           # one prompt, one task: the worker sees no micro-task one-hot
render:
  views: [wide_view]
