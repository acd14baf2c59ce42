# Stage 2 over any Stage-1 worker (`rmtl train stage2 --worker RUN_DIR` picks the preset made
# for the worker's preset, stage2/oracle, stage2/surrogate or paper/stage2_rmtl, and this one
# otherwise). Everything as the paper's Stage 2; the reward comes from the worker's run.
extends: paper/stage2_rmtl.yaml
preset: stage2
