name: oracle_150k
out_dir: runs/bench-sweep
seeds:
- 0
- 1
set:
- run.total_steps=150000
- run.threads=1
- eval.every_steps=25000
resources:
  cpu: 1.0
  gpu: 0.0
max_concurrent: null
eval:
  episodes: 200
  difficulty: 1.0
  seed: 0
  n_envs: 8
trials:
- preset: oracle
  name: null
  set: []
  resources: null
  seeds: null
- preset: oracle
  name: oracle-no_curriculum
  set:
  - curriculum.enabled=false
  - 'curriculum.stages=[{d_range: [1.0, 1.0], difficulty: 1.0, min_episodes: 0, threshold:
    null}]'
  resources: null
  seeds: null
