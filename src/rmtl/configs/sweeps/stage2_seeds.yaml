# Stage 2 over training seeds (PRIVILEGED rewards), over the workers of the frontier_seeds sweep
# (run it first: `rmtl sweep frontier_seeds`): does the learned manager's *choice* add anything
# beyond Stage 2's extra training of the worker? Every trial's manager, its own fine-tuned worker
# under the rule (`TRIAL@rule`) and the Stage-1 worker under the rule, on 1000 paired seeds, with
# the table over seeds:
#   rmtl compare --sweep runs/sweeps/stage2_seeds --episodes 1000 --out DIR
# `paper`: the paper's recipe (segment_return: reward, baseline: none); `invariant`: the
# choice-invariant return with the value baseline (segment_return: rule_reward, baseline: value),
# the measured fix for a reward that pays a later micro-task more (docs/results.md, "Stage 2").
# The banded worker is where that hazard is largest. 200k env steps each (50k frozen).
# Why fine-tuning costs the worker points (one seed lost 2-8 of them on the lift): `frozen` keeps
# the actor frozen for the whole run (the manager's choices alone, over the very Stage-1 worker);
# `decay` lets the fine-tuning rate fall linearly from 1e-4 to 0 at the run's end
# (stage2.finetune_schedule: linear), annealed again as the Stage-1 worker was (ppo.lr_schedule:
# linear). On pick-and-place (one seed, docs/results.md) the paper's constant 1e-4 cost the worker
# 9.6 points under the rule, PPO early stopping at target_kl 0.01 13.6, and the decay none (+2.0).
# Stage 2 logs the drift (worker_kl_to_stage1_on_rule / _off_rule).
name: stage2_seeds
seeds: [0, 1, 2]
set:
  run.threads: 1
  env.vec_env: dummy
resources: {cpu: 1}
eval: {episodes: 200, difficulty: 1.0, seed: 0, n_envs: 8}
trials:
  - name: oracle-paper
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/oracle-seed{seed}
  - name: oracle-invariant
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/oracle-seed{seed}
    set: {selector.segment_return: rule_reward, selector.baseline: value}
  - name: oracle-invariant-frozen
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/oracle-seed{seed}
    set: {selector.segment_return: rule_reward, selector.baseline: value, stage2.freeze_steps: 1000000000}
  - name: oracle-invariant-decay
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/oracle-seed{seed}
    set: {selector.segment_return: rule_reward, selector.baseline: value, stage2.finetune_schedule: linear}
  - name: default-invariant
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/default-calibrated-seed{seed}
    set: {selector.segment_return: rule_reward, selector.baseline: value}
  - name: hard-invariant
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/hard-calibrated-seed{seed}
    set: {selector.segment_return: rule_reward, selector.baseline: value}
  - name: hard_banded-paper
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/hard-banded-seed{seed}
  - name: hard_banded-invariant
    preset: stage2
    worker: runs/sweeps/frontier_seeds/trials/hard-banded-seed{seed}
    set: {selector.segment_return: rule_reward, selector.baseline: value}
