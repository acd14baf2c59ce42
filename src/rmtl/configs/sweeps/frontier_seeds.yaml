# The learnability frontier over training seeds (PRIVILEGED surrogate VLM): surrogate settings
# default / hard / very_hard x shapings calibrated / banded, the zero-signal control of each
# shaping, and the PRIVILEGED oracle as the ceiling; 3 seeds, 300k env steps, 200 paired-seed
# episodes at d = 1 each. Seed 0 of the default, hard and zero-signal cells repeats the one-seed
# frontier (docs/results.md, "The learnability frontier", measured with older code: a check that
# it reproduces), and every trial is a worker for Stage 2 over seeds (the stage2_seeds sweep).
# The surrogate renders nothing, so in-process envs (env.vec_env: dummy) save 16 worker processes
# per trial. Each setting's VOC: `rmtl reward-report surrogate/very_hard --episodes 20 --out DIR`.
name: frontier_seeds
seeds: [0, 1, 2]
set:
  run.threads: 1
  run.total_steps: 300000
  env.vec_env: dummy
resources: {cpu: 1}
eval: {episodes: 200, difficulty: 1.0, seed: 0, n_envs: 8}
trials:
  - {name: very_hard-calibrated, preset: surrogate/very_hard, set: {shaping.mode: calibrated}}
  - {name: very_hard-banded, preset: surrogate/very_hard, set: {shaping.mode: banded}}
  - {name: hard-calibrated, preset: surrogate/hard, set: {shaping.mode: calibrated}}
  - {name: hard-banded, preset: surrogate/hard, set: {shaping.mode: banded}}
  - {name: zero_signal-calibrated, preset: surrogate/zero_signal, set: {shaping.mode: calibrated}}
  - {name: zero_signal-banded, preset: surrogate/zero_signal, set: {shaping.mode: banded}}
  - {name: default-calibrated, preset: surrogate, set: {shaping.mode: calibrated}}
  - {name: default-banded, preset: surrogate, set: {shaping.mode: banded}}
  - {name: oracle, preset: oracle}
