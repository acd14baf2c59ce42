# PRIVILEGED surrogate VLM: everything as the paper's Stage-1 run (6 views, alpha 0.9, banded
# shaping, curriculum, rule, PPO, 16 envs) except the VLM, whose embeddings are computed from
# simulator state with CLIP-like geometry (docs/method.md, "Surrogate VLM"). No weights, no
# rendering: as fast as the oracle on the CPU. It measures whether scorer + shaping + PPO turn a
# small, noisy signal into learning; its numbers are never the VLM method's.
extends: paper/stage1_rmtl.yaml
preset: surrogate
privileged: true
vlm:
  model: surrogate
  device: cpu
  surrogate:
    signal: 0.02              # image-text cosine rise over a whole micro-task
    noise: 0.01               # per-view, per-frame noise std on each cosine
    bias: 0.01                # fixed per-view, per-prompt offset std
    crosstalk: 0.5            # other prompts respond with half the signal
    prompt_baseline_cos: 0.8
    prompt_prompt_cos: 0.8
    image_text_cos: 0.25
ppo:
  # as the oracle preset: the constant paper rate overshoots late in a 300k run (docs/results.md)
  lr_schedule: linear
run:
  total_steps: 300000
  checkpoint_every: 50000
eval:
  every_steps: 20000
  episodes: 100
