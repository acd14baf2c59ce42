# The paper's grid with the real VLM (PE-Core-bigG-14-448; needs the weights and GPUs): RMTL and
# the four ablations, 3 seeds each, 600k env steps (the presets' budget). Four trials share one
# GPU and one copy of the VLM per GPU (vlm.backend: ray): each trial sends its frames to the
# shared scorer instead of loading ~9 GiB of weights (fp32; 4.5 GiB in bf16) itself.
name: paper_grid
seeds: [0, 1, 2]
set:
  vlm.backend: ray
resources: {cpu: 4, gpu: 0.25}
eval: {episodes: 1000, difficulty: 1.0, seed: 0, n_envs: 8}
trials:
  - preset: paper/stage1_rmtl
  - preset: ablations/no_curriculum
  - preset: ablations/single_prompt_6views
  - preset: ablations/single_prompt_wide_view
  - preset: ablations/plain_ppo
