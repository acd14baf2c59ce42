# PRIVILEGED surrogate VLM (embeddings from simulator state) on task franka_kitchen, learned by the
# off-policy worker of sac/surrogate (calibrated shaping, whose zero-signal control stays at 0 on
# the Fetch tasks) at kitchen/oracle's settings. Its numbers measure the machinery, never the VLM
# method's.
extends: ../sac/surrogate.yaml
preset: kitchen/surrogate
task: franka_kitchen
offpolicy:
  gradient_steps: 8
run:
  total_steps: 2000000
eval:
  every_steps: 50000
  episodes: 50
