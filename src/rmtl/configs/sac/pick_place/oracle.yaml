# PRIVILEGED banded per-micro-task geometric reward on task fetch_pick_place (four micro-tasks),
# learned by the off-policy worker of sac/oracle (the machinery's upper bound; not a VLM method).
extends: ../oracle.yaml
preset: sac/pick_place/oracle
task: fetch_pick_place
run:
  total_steps: 1000000
