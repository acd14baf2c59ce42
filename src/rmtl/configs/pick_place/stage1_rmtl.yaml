# The paper's Stage-1 recipe (PE-Core-bigG-14-448, 6 views, alpha 0.9, banded shaping, reverse
# curriculum, rule, PPO, 16 envs) on task fetch_pick_place; its micro-tasks, prompts, rule, horizon and
# curriculum are the task's (`rmtl tasks fetch_pick_place`). Needs the real weights and a GPU.
extends: ../paper/stage1_rmtl.yaml
preset: pick_place/stage1_rmtl
task: fetch_pick_place
