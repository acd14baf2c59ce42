# The paper's Stage-1 run (Table "Stage-1 training setup"): PE-Core-bigG-14-448, 6 views, alpha 0.9,
# banded shaping (docs/method.md), reverse curriculum, distance rule, SB3 PPO, 16 envs.
# Needs the real weights (fetched from the model hub on first use, or vlm.pretrained=/path) and a GPU.
# The task's facts -- micro-task prompts, the rule's bins, the curriculum stages, the 40-step
# horizon, the six views -- come from the task spec (`rmtl tasks fetch_lift`); `rmtl config
# paper/stage1_rmtl` prints them resolved.
preset: paper/stage1_rmtl
task: fetch_lift
env:
  n_envs: 16
  visual_domain: true
  phases: true
render:
  resolution: model        # render at the VLM input (448); the paper rendered 720 and resized
vlm:
  model: PE-Core-bigG-14-448
  pretrained: meta
  device: auto
  precision: auto
  batch_size: 64
scorer:
  mode: micro_task
  alpha: 0.9
shaping:
  # banded (the default, chosen by data): fixed bands in micro-task order -- the rule's staircase
  # -- plus the VLM's calibrated progress within each band. It departs from the paper's literal
  # formula (`literal`, per-episode bounds from 0.45/0.70), which outputs 0 on every step at real
  # score scales (unit embeddings at alpha 0.9 score ~0.94-0.98) and so carries no signal. Over
  # three training seeds per cell `banded` learned more than `calibrated` (continuity at switches,
  # the reward the VLM's alone) at every signal strength -- pooled 0.915 vs 0.643 at VOC 0.54,
  # 0.652 vs 0.292 at 0.19, 0.308 vs 0.003 at 0.11 -- with both zero-signal controls at 0.00, and
  # only `banded` learned pick-and-place. `--set shaping.mode=calibrated` is the VLM-only reward
  # (docs/method.md, "Reward shaping"); the reward report shows the VLM's own ranking beside it.
  mode: banded
  init_lo: 0.45
  init_hi: 0.70
  rate: 0.01
  window: 3
  trend_weight: 0.3
  momentum_weight: 0.3
  drop_penalty: 2.0
reward:
  mode: vlm
  success_bonus: 1.0
curriculum:
  enabled: true
  window: 100
selector:
  kind: rule
ppo:
  learning_rate: 3.0e-4
  n_steps: 40
  batch_size: 64
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch: [256, 256]
  normalize_obs: true
eval:
  every_steps: 20000
  episodes: 100
  difficulty: 1.0
run:
  total_steps: 600000
  checkpoint_every: 40000
  keep_checkpoints: 5          # 560k, the paper's Stage-2 worker (--worker RUN@560k), stays
