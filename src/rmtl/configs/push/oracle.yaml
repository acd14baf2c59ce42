# PRIVILEGED banded per-micro-task geometric reward on task fetch_push (the machinery's upper bound).
extends: ../oracle.yaml
preset: push/oracle
task: fetch_push
run:
  total_steps: 500000
