# PRIVILEGED surrogate VLM on task fetch_pick_place: everything as pick_place/stage1_rmtl except the VLM, whose
# embeddings are computed from simulator state (the task's privileged micro-task progress).
extends: ../surrogate.yaml
preset: pick_place/surrogate
task: fetch_pick_place
run:
  total_steps: 1000000
