# Stage 2 over a pick_place/oracle worker (PRIVILEGED reward, as the worker's run says), the paper's
# manager recipe. `rmtl train stage2 --worker runs/pick_place-oracle-...`
extends: ../../paper/stage2_rmtl.yaml
preset: stage2/pick_place/oracle
task: fetch_pick_place
