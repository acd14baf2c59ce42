# The paper's dense reference: -||gripper - object|| + success bonus. PRIVILEGED (reads sim state).
# No rendering and no VLM: runs fast on the CPU.
extends: paper/stage1_rmtl.yaml
preset: dense
privileged: true
reward:
  mode: dense
render:
  resolution: 224
