# Stage 2 over an `oracle` worker: the PRIVILEGED banded geometric reward (the worker's run says
# so), the paper's manager recipe. `rmtl train stage2 --worker runs/oracle-...`
extends: ../paper/stage2_rmtl.yaml
preset: stage2/oracle
