# Stage 2 over a `surrogate` worker: the PRIVILEGED surrogate VLM reward (the worker's run says
# so), the paper's manager recipe. `rmtl train stage2 --worker runs/surrogate-...`
extends: ../paper/stage2_rmtl.yaml
preset: stage2/surrogate
