# Ablation: one global prompt, the single wide_view camera.
extends: ../paper/stage1_rmtl.yaml
preset: ablations/single_prompt_wide_view
scorer:
  mode: single_prompt
render:
  views: [wide_view]
