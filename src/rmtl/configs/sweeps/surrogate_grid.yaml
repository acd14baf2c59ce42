# The paper's grid on a CPU machine with the PRIVILEGED surrogate VLM (embeddings from simulator
# state with CLIP-like geometry): RMTL, no curriculum, the non-hierarchical worker, 3 seeds, 300k
# env steps. It measures whether scorer + shaping + PPO learn from a small noisy signal.
name: surrogate_grid
seeds: [0, 1, 2]
set:
  run.threads: 1
resources: {cpu: 1}
eval: {episodes: 1000, difficulty: 1.0, seed: 0, n_envs: 8}
trials:
  - preset: surrogate
  - name: surrogate-no_curriculum
    preset: surrogate
    set:
      curriculum.enabled: false
      curriculum.stages: [{difficulty: 1.0, d_range: [1.0, 1.0], threshold: null, min_episodes: 0}]
  - name: surrogate-plain_ppo
    preset: surrogate
    set: {env.phases: false}
