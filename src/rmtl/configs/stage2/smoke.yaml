# Stage 2 in a few minutes on a CPU, for checking the pipeline over a `smoke` worker: a short
# warm start and run; everything else as the paper's Stage 2.
extends: ../paper/stage2_rmtl.yaml
preset: stage2/smoke
selector:
  kind: manager
  bc_episodes: 8
  bc_updates: 50
  bc_min_segments: 16
stage2:
  freeze_steps: 160
run:
  total_steps: 480
  checkpoint_every: 320
eval:
  every_steps: 320
  episodes: 4
  n_envs: 4
