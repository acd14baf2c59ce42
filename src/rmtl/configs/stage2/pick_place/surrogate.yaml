# Stage 2 over a pick_place/surrogate worker (PRIVILEGED reward, as the worker's run says), the paper's
# manager recipe. `rmtl train stage2 --worker runs/pick_place-surrogate-...`
extends: ../../paper/stage2_rmtl.yaml
preset: stage2/pick_place/surrogate
task: fetch_pick_place
