# PRIVILEGED banded per-micro-task geometric reward on task fetch_pick_place (the machinery's upper bound).
extends: ../oracle.yaml
preset: pick_place/oracle
task: fetch_pick_place
run:
  total_steps: 1000000
