# A CPU-sized sweep (PRIVILEGED oracle reward): the oracle preset and its no-curriculum ablation
# (every episode at d = 1), two seeds each, 150k env steps; two trials at a time on 2 cores.
#   rmtl sweep oracle_150k            # Ctrl-C, then: rmtl sweep runs/sweeps/oracle_150k --resume
name: oracle_150k
seeds: [0, 1]
set:
  run.total_steps: 150000
  run.threads: 1            # one torch thread per trial: two trials share 2 cores
  eval.every_steps: 25000
resources: {cpu: 1}
eval: {episodes: 200, difficulty: 1.0, seed: 0, n_envs: 8}
trials:
  - preset: oracle
  - name: oracle-no_curriculum
    preset: oracle
    set:
      curriculum.enabled: false
      curriculum.stages: [{difficulty: 1.0, d_range: [1.0, 1.0], threshold: null, min_episodes: 0}]
