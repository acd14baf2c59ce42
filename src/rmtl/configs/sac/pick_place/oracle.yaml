# PRIVILEGED banded per-micro-task geometric reward on task fetch_pick_place (four micro-tasks),
# learned by the off-policy worker of sac/oracle (the machinery's upper bound; not a VLM method).
extends: ../oracle.yaml
preset: sac/pick_place/oracle
task: fetch_pick_place
offpolicy:
  gradient_steps: 8       # half a gradient step per transition of the 16 envs (measured: 0.97 at 50k)
run:
  total_steps: 1000000
