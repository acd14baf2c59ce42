# PRIVILEGED surrogate VLM (embeddings from simulator state) on task fetch_pick_place, learned by
# the off-policy worker of sac/pick_place/oracle under sac/surrogate's calibrated shaping: under
# `banded` the zero-signal control learns pick-and-place too (0.32 at 50k env steps, training
# seed 0; docs/results.md, "Workers"), as it does the lift. Its numbers measure the machinery,
# never the VLM method's.
extends: ../surrogate.yaml   # sac/surrogate
preset: sac/pick_place/surrogate
task: fetch_pick_place
offpolicy:
  gradient_steps: 8       # as sac/pick_place/oracle
run:
  total_steps: 1000000
