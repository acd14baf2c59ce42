# The paper's grid on a CPU machine, with the PRIVILEGED oracle reward in place of the VLM: RMTL,
# no curriculum, and the non-hierarchical worker (no phase one-hot), 3 seeds, 300k env steps.
# (The single-prompt ablations need a VLM: see paper_grid.) It measures the machinery only.
name: oracle_grid
seeds: [0, 1, 2]
set:
  run.threads: 1
resources: {cpu: 1}
eval: {episodes: 1000, difficulty: 1.0, seed: 0, n_envs: 8}
trials:
  - preset: oracle
  - name: oracle-no_curriculum
    preset: oracle
    set:
      curriculum.enabled: false
      curriculum.stages: [{difficulty: 1.0, d_range: [1.0, 1.0], threshold: null, min_episodes: 0}]
  - name: oracle-plain_ppo
    preset: oracle
    set: {env.phases: false}
