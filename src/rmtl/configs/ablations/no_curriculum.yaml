# Ablation: no reverse curriculum; every episode starts from the last stage's range d in [0.75, 1].
extends: ../paper/stage1_rmtl.yaml
preset: ablations/no_curriculum
curriculum:
  enabled: false
