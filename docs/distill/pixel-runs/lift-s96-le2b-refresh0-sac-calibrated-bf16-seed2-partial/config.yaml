task: fetch_lift
preset: sac/surrogate
privileged: true
env:
  n_envs: 16
  vec_env: auto
  max_episode_steps: 40
  visual_domain: true
  phases: true
render:
  views:
  - wide_view
  - front
  - front_side
  - isometric
  - side
  - close_up
  resolution: model
  extra_cameras: {}
  transport: shared
vlm:
  backend: local
  ray:
    address: null
    batch_wait_ms: 2.0
    max_batch: 256
    threads: null
  model: PE-Core-T-16-384
  pretrained: /work/runs/s13/lift-s96-le2-refresh0
  device: cpu
  precision: bf16
  batch_size: 64
  image_size: null
  surrogate:
    signal: 0.02
    noise: 0.01
    bias: 0.01
    crosstalk: 0.5
    prompt_baseline_cos: 0.8
    prompt_prompt_cos: 0.8
    image_text_cos: 0.25
    dim: 256
    seed: null
    render: false
  simulated:
    latency_s: 0.5
    images: 96
    image_size: 448
    dim: 64
  overlap: true
  overlap_depth: 2
scorer:
  mode: micro_task
  alpha: 0.9
  baseline_prompt: a robot gripper and a red cube on a table
  prompts:
  - a two-finger robot gripper with open jaws centered above a red cube
  - a robot gripper pinching a red cube between two fingers
  - a robot gripper lifting a red cube between its fingers
  single_prompt: a robot gripper lifting a red cube
  negative_prompt: null
  negative_weight: 0.0
shaping:
  mode: calibrated
  init_lo: 0.45
  init_hi: 0.7
  rate: 0.01
  window: 3
  trend_weight: 0.3
  momentum_weight: 0.3
  momentum_decay: 0.7
  drop_penalty: 2.0
  min_range: 0.001
  calib_z: 3.0
  smooth: 0.0
  potential_gamma: null
reward:
  mode: vlm
  success_bonus: 1.0
curriculum:
  enabled: true
  window: 100
  stages:
  - difficulty: 0.0
    d_range:
    - 0.0
    - 0.08
    threshold: 0.5
    min_episodes: 50
  - difficulty: 0.15
    d_range:
    - 0.08
    - 0.25
    threshold: 0.5
    min_episodes: 80
  - difficulty: 0.4
    d_range:
    - 0.25
    - 0.5
    threshold: 0.45
    min_episodes: 120
  - difficulty: 0.65
    d_range:
    - 0.5
    - 0.75
    threshold: 0.4
    min_episodes: 150
  - difficulty: 1.0
    d_range:
    - 0.75
    - 1.0
    threshold: null
    min_episodes: 0
selector:
  kind: rule
  bins:
  - 0.04
  - 0.15
stage2:
  worker: null
  freeze_steps: 50000
  finetune_lr: 0.0001
  update_every: 40
  finetune_schedule: constant
worker:
  algo: sac
ppo:
  learning_rate: 0.0003
  lr_schedule: constant
  n_steps: 40
  batch_size: 64
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  net_arch:
  - 256
  - 256
  normalize_obs: true
  device: cpu
offpolicy:
  learning_rate: 0.001
  lr_schedule: constant
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  tau: 0.05
  gamma: 0.95
  train_freq: 1
  gradient_steps: 8
  ent_coef: auto
  net_arch:
  - 256
  - 256
  - 256
  n_critics: 2
  n_quantiles: 25
  top_quantiles_to_drop_per_net: 2
  replay_reward: stored
  log_every: 640
eval:
  every_steps: 10000
  episodes: 100
  difficulty: 1.0
  seed: 10000
  n_envs: 8
run:
  total_steps: 150000
  seed: 2
  out_dir: /work/runs/s13
  name: le2-refresh0-stage1-seed2
  checkpoint_every: 10000
  keep_checkpoints: 2
  progress: false
  tensorboard: true
  threads: 1
distill:
  student: PE-Core-T-16-384
  resolution: 64
  episodes: 150
  kinds:
  - expert
  - failed
  - noisy
  - random
  difficulties:
  - 0.0
  - 0.25
  - 0.5
  - 0.75
  - 1.0
  past_success: false
  noise: 0.5
  label_every: 1
  wander_hold: 10
  seed: 1000000
  epochs: 10
  batch_size: 128
  lr: 0.0003
  weight_decay: 0.05
  standardise: prompt
  embed_weight: 0.0
  val_every: 10
  shard_episodes: 10
  policy_episodes: 40
  refresh_epochs: 3
  refresh_lr: 0.0001
