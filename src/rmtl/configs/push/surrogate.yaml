# PRIVILEGED surrogate VLM on task fetch_push: everything as push/stage1_rmtl except the VLM, whose
# embeddings are computed from simulator state (the task's privileged micro-task progress).
extends: ../surrogate.yaml
preset: push/surrogate
task: fetch_push
run:
  total_steps: 500000
