# Stage 2 over a push/surrogate worker (PRIVILEGED reward, as the worker's run says), the paper's
# manager recipe. `rmtl train stage2 --worker runs/push-surrogate-...`
extends: ../../paper/stage2_rmtl.yaml
preset: stage2/push/surrogate
task: fetch_push
