# Ablation: no reverse curriculum; every episode starts at d = 1 (the paper's random init: gripper
# anywhere in the workspace), not in the last curriculum stage's range [0.75, 1].
extends: ../paper/stage1_rmtl.yaml
preset: ablations/no_curriculum
curriculum:
  enabled: false
  stages:
    - {difficulty: 1.0, d_range: [1.0, 1.0], threshold: null, min_episodes: 0}
