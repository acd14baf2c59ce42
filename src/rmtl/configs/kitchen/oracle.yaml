# PRIVILEGED banded per-micro-task reward on task franka_kitchen (FrankaKitchen-v1's Franka arm,
# four subtasks: microwave, kettle, light switch, slide cabinet), learned by the off-policy worker
# of sac/oracle at half a gradient step per transition (the machinery's upper bound; not a VLM
# method). Progress per subtask: the env's own joint distance and the end effector's distance to
# the subtask's handle.
extends: ../sac/oracle.yaml
preset: kitchen/oracle
task: franka_kitchen
offpolicy:
  gradient_steps: 8       # half a gradient step per transition of the 16 envs
run:
  total_steps: 2000000
eval:
  every_steps: 50000      # 280-step episodes: 50 of them are 14k env steps
  episodes: 50
