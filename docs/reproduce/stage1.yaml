name: stage1
out_dir: /work/main/runs/s24/reproduce
seeds:
- 0
set:
- privileged=true
- vlm.model=surrogate
- vlm.device=cpu
- ppo.lr_schedule=linear
- env.vec_env=dummy
- run.total_steps=300000
- run.checkpoint_every=20000
- run.keep_checkpoints=5
- run.threads=1
resources:
  cpu: 1
max_concurrent: null
eval:
  episodes: 200
  difficulty: 1.0
  seed: 0
  n_envs: 8
trials:
- name: rmtl
  preset: paper/stage1_rmtl
- name: single_prompt_6views
  preset: ablations/single_prompt_6views
- name: single_prompt_wide_view
  preset: ablations/single_prompt_wide_view
- name: no_curriculum
  preset: ablations/no_curriculum
- name: plain_ppo
  preset: ablations/plain_ppo
