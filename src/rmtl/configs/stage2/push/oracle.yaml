# Stage 2 over a push/oracle worker (PRIVILEGED reward, as the worker's run says), the paper's
# manager recipe. `rmtl train stage2 --worker runs/push-oracle-...`
extends: ../../paper/stage2_rmtl.yaml
preset: stage2/push/oracle
task: fetch_push
