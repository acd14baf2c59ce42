name: stage2
out_dir: /work/main/runs/s24/reproduce
seeds:
- 0
set:
- run.total_steps=100000
- stage2.freeze_steps=25000
- run.threads=1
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
- preset: paper/stage2_rmtl
  name: manager
  set: []
  resources: null
  seeds: null
  worker: /work/main/runs/s24/reproduce/stage1/trials/rmtl-seed{seed}@280000
