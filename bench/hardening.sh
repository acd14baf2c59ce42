#!/usr/bin/env bash
# Bad inputs and faults as a user meets them, each run through the CLI: prints one row per probe
# with the exit code, how many lines it wrote to stderr (traceback lines counted) and the first.
# Every probe should give rc 0 (it survives) or one line (rc 1: the filesystem, 2: bad input).
#
#   bash bench/hardening.sh            # tmpfs probes (full disk, read-only mount) need root
#
# Scratch files go to a temporary folder, removed at the end.
set -uo pipefail
cd "$(dirname "$0")/.."
R=${RMTL:-$PWD/.venv/bin/rmtl}
PY=${PYTHON:-$PWD/.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_NUM_THREADS=1
T=$(mktemp -d)
MOUNTS=()
cleanup() { for m in "${MOUNTS[@]+"${MOUNTS[@]}"}"; do umount "$m" 2>/dev/null; done; rm -rf "$T"; }
trap cleanup EXIT
TINY=(--set env.n_envs=2 --set env.vec_env=dummy --set ppo.n_steps=40 --set ppo.batch_size=40
  --set ppo.n_epochs=2 --set run.total_steps=160 --set run.checkpoint_every=80
  --set eval.every_steps=0 --set run.progress=false)

printf '| probe | rc | stderr lines | first line |\n|---|---|---|---|\n'
probe() {  # probe NAME CMD...: run CMD, print its row
  local name=$1; shift
  "$@" > "$T/out" 2> "$T/err"
  local rc=$?
  grep -v -e '^note: ' -e '^WARNING:root:No pretrained' -e '^$' "$T/err" > "$T/err2"
  local n; n=$(wc -l < "$T/err2")
  printf '| %s | %s | %s | %s |\n' "$name" "$rc" "$n" "$(head -n 1 "$T/err2" | cut -c1-150)"
}

printf 'extends: oracle\nrun:\n  total_steps: 100\n' > "$T/by_name.yaml"
printf 'extends: no_such_base.yaml\n' > "$T/missing.yaml"
probe "extends: a shipped preset's name" "$R" config "$T/by_name.yaml"
probe "extends: a missing file" "$R" config "$T/missing.yaml"
probe "train surrogate, unrealisable cosines" "$R" train surrogate \
  --set vlm.surrogate.prompt_prompt_cos=0.1 --set run.out_dir="$T/r"
probe "config surrogate, unrealisable cosines" "$R" config surrogate \
  --set vlm.surrogate.prompt_prompt_cos=0.1
probe "reward-report, unrealisable cosines" "$R" reward-report surrogate \
  --set vlm.surrogate.prompt_prompt_cos=0.1 --out "$T/rr1"
[ -e "$T/rr1" ] && echo "  ! reward-report left $T/rr1"
probe "reward-report surrogate, views [close_up]" "$R" reward-report surrogate \
  --set 'render.views=[close_up]' --episodes 2 --bootstrap 0 --alphas 0.5 --out "$T/rr2"
probe "train oracle, views []" "$R" train oracle --set 'render.views=[]' --set run.out_dir="$T/r"
probe "MUJOCO_GL=osmesa render" env MUJOCO_GL=osmesa "$R" render --out "$T/v.png"
probe "MUJOCO_GL=osmesa train smoke" env MUJOCO_GL=osmesa "$R" train smoke \
  --set run.out_dir="$T/osm"
[ -e "$T/osm" ] && echo "  ! train left $T/osm"

"$R" train oracle "${TINY[@]}" --set run.out_dir="$T/runs" --set run.name=ok > /dev/null 2>&1
cp -r "$T/runs/ok" "$T/runs/lockdir"
rm -f "$T/runs/lockdir/.lock" && mkdir "$T/runs/lockdir/.lock"
probe ".lock that is a folder" "$R" train --resume "$T/runs/lockdir"
cp -r "$T/runs/ok" "$T/runs/never"
rm -rf "$T/runs/never/checkpoints" "$T/runs/never/.lock"
probe "resume of a run killed before its first checkpoint" "$R" train --resume "$T/runs/never"

"$PY" - "$T" <<'EOF'
import sys
from rmtl.sweep.run import prepare
t = sys.argv[1]
open(f"{t}/s.yaml", "w").write(f"out_dir: {t}/sw\ntrials: [{{preset: oracle}}]\nseeds: [0]\n")
prepare(f"{t}/s.yaml", resume=False)
EOF
"$PY" -c "import sys, time; from rmtl.run.lock import RunLock; RunLock(sys.argv[1]).acquire(); \
print('held', flush=True); time.sleep(120)" "$T/sw/s" > "$T/held" &
HOLDER=$!
while [ "$(cat "$T/held" 2>/dev/null)" != held ]; do sleep 0.2; done
probe "a second sweep driver (--resume)" "$R" sweep "$T/sw/s" --resume
kill $HOLDER 2>/dev/null

if [ "$(id -u)" = 0 ]; then
  mkdir -p "$T/tiny" "$T/ro"
  mount -t tmpfs -o size=600k tmpfs "$T/tiny" && MOUNTS+=("$T/tiny")
  probe "disk full during a checkpoint (600 kB tmpfs)" "$R" train oracle "${TINY[@]}" \
    --set run.out_dir="$T/tiny" --set run.name=full
  left=$(find "$T/tiny" -name '.tmp-*' | wc -l)
  echo "  (temporaries left: $left)"
  mount -t tmpfs -o size=8m tmpfs "$T/ro" && MOUNTS+=("$T/ro")
  cp -r "$T/runs/ok" "$T/ro/run" && rm -f "$T/ro/run/.lock"
  mount -o remount,ro "$T/ro"
  probe "read-only parent of run.out_dir" "$R" train oracle "${TINY[@]}" \
    --set run.out_dir="$T/ro/new"
  probe "read-only run dir on --resume" "$R" train --resume "$T/ro/run"
  probe "eval of a run on a read-only mount" "$R" eval "$T/ro/run" --episodes 2 --n-envs 2
else
  echo "(not root: the tmpfs probes -- full disk, read-only mount -- were skipped)"
fi
