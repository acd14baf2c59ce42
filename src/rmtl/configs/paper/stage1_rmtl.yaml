# The paper's Stage-1 run (Table "Stage-1 training setup"): PE-Core-bigG-14-448, 6 views, alpha 0.9,
# calibrated shaping (docs/method.md), reverse curriculum, distance rule, SB3 PPO, 16 envs.
# Needs the real weights (fetched from the model hub on first use, or vlm.pretrained=/path) and a GPU.
preset: paper/stage1_rmtl
env:
  n_envs: 16
  max_episode_steps: 40
  visual_domain: true
  phases: true
render:
  views: [wide_view, front, front_side, isometric, side, close_up]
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
  baseline_prompt: "a robot gripper and a red cube on a table"
  prompts:
    - "a two-finger robot gripper with open jaws centered above a red cube"
    - "a robot gripper pinching a red cube between two fingers"
    - "a robot gripper lifting a red cube between its fingers"
shaping:
  # calibrated: the first formula (`literal`, per-episode bounds from 0.45/0.70) outputs 0 on
  # every step at real score scales (unit embeddings at alpha 0.9 score ~0.94-0.98); calibrated
  # bounds carry the score's variation whatever its scale (docs/method.md, "Reward shaping").
  mode: calibrated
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
  stages:
    - {difficulty: 0.0, d_range: [0.0, 0.08], threshold: 0.5, min_episodes: 50}
    - {difficulty: 0.15, d_range: [0.08, 0.25], threshold: 0.5, min_episodes: 80}
    - {difficulty: 0.4, d_range: [0.25, 0.50], threshold: 0.45, min_episodes: 120}
    - {difficulty: 0.65, d_range: [0.50, 0.75], threshold: 0.4, min_episodes: 150}
    - {difficulty: 1.0, d_range: [0.75, 1.0], threshold: null, min_episodes: 0}
selector:
  kind: rule
  bins: [0.04, 0.15]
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
