# The paper's Stage 2: a learned micro-task manager over the Stage-1 worker -- in the paper its
# 560k checkpoint: `rmtl train paper/stage2_rmtl --worker RUN_DIR@560k` (paper/stage1_rmtl
# checkpoints every 40k and keeps the last 5, 560k among them). The reward, env, views and PPO
# shapes come from the worker's run; this file gives the manager and the run. MLP [128, 128] + softmax, one
# decision every H = 3 steps, BC warm start on 250 rule-guided episodes (3500 updates, batch 64),
# then REINFORCE on z-scored segment returns (entropy 0.01, KL-to-rule 0.30, epsilon 0.2); the
# worker's actor frozen for 50k env steps, then fine-tuned at lr 1e-4; ~200k env steps.
extends: stage1_rmtl.yaml
preset: paper/stage2_rmtl
selector:
  kind: manager
  hidden: [128, 128]
  hold: 3
  epsilon: 0.2
  learning_rate: 3.0e-4
  entropy_coef: 0.01
  kl_coef: 0.30
  segment_return: reward       # the paper's recipe (docs/method.md, "Stage 2": the hazard)
  baseline: none               # the paper's z-scored returns; `value`: minus a learned V(s)
  bc_episodes: 250
  bc_updates: 3500
  bc_batch_size: 64
  bc_learning_rate: 1.0e-3
  bc_min_segments: 512
stage2:
  freeze_steps: 50000
  finetune_lr: 1.0e-4
curriculum:
  enabled: false               # Stage 2 starts at the curriculum's last stage
run:
  total_steps: 200000
  checkpoint_every: 50000
eval:
  every_steps: 50000
  episodes: 100
