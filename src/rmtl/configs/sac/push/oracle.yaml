# PRIVILEGED banded per-micro-task geometric reward on task fetch_push (three micro-tasks), learned
# by the off-policy worker of sac/oracle at sac/pick_place/oracle's half a gradient step per
# transition (the machinery's upper bound; not a VLM method).
extends: ../oracle.yaml
preset: sac/push/oracle
task: fetch_push
offpolicy:
  gradient_steps: 8       # half a gradient step per transition of the 16 envs, as pick-and-place
run:
  total_steps: 500000
