#!/usr/bin/env bash
# rmtl sweep on this machine (local Ray), PRIVILEGED oracle reward: the `oracle_150k` sweep (oracle
# and its no-curriculum ablation x 2 seeds, 150k env steps, two trials at a time with one torch
# thread each), interrupted with SIGINT once the first two trials are done and another has a
# checkpoint, resumed with --resume; then the same four runs one after another (each with the
# whole machine: torch's default threads), each evaluated the same way. Prints the sweep's report,
# both wall times and their ratio (sweep / one after another).
#
#   bash bench/sweep.sh                   # ~56 min on 2 cores
#   OUT=/tmp/sweep-bench bash bench/sweep.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/bench-sweep}
R=.venv/bin/rmtl
PY=.venv/bin/python
SW="$OUT/oracle_150k"
if [ -e "$SW" ] || [ -e "$OUT/sequential" ]; then
  echo "bench/sweep.sh: $SW or $OUT/sequential exists; remove it or set OUT" >&2
  exit 2
fi
mkdir -p "$OUT"
halfway() {  # the first two trials done and an unfinished one with a checkpoint
  $PY - "$SW" <<'PY'
import json, sys
from pathlib import Path
sw = Path(sys.argv[1])
status = {p.stem: json.loads(p.read_text()).get("status") for p in (sw / "state").glob("*.json")}
done = [n for n, s in status.items() if s == "done"]
ck = [n for n, s in status.items() if s != "done" and any((sw / "trials" / n / "checkpoints").glob("step_*"))]
sys.exit(0 if len(done) >= 2 and ck else 1)
PY
}
t0=$(date +%s)
$R sweep oracle_150k --out "$OUT" > "$OUT/session1.log" 2>&1 &
pid=$!
until halfway 2>/dev/null; do
  kill -0 $pid 2>/dev/null || { echo "the sweep ended before halfway" >&2; tail "$OUT/session1.log" >&2; exit 1; }
  sleep 5
done
kill -INT $pid
rc=0; wait $pid || rc=$?
t1=$(date +%s)
echo "session 1: interrupted after $((t1 - t0)) s (rc $rc); trials:"
for f in "$SW"/state/*.json; do echo "  $(basename "$f" .json): $($PY -c "import json,sys; print(json.load(open(sys.argv[1]))['status'])" "$f")"; done
$R sweep "$SW" --resume > "$OUT/session2.log" 2>&1
t2=$(date +%s)
grep -E "^sweep|trials" "$OUT/session2.log" | head -3
echo "session 2 (--resume): $((t2 - t1)) s"
cat "$SW/report.md"

# the same four runs, one after another, each alone on the machine
mkdir -p "$OUT/sequential"
$PY - "$SW" "$OUT/sequential" > "$OUT/sequential.cmds" <<'PY'
import json, shlex, sys
from pathlib import Path
sw, seq = Path(sys.argv[1]), Path(sys.argv[2])
for t in json.loads((sw / "trials.json").read_text()):
    over = [o for o in t["overrides"] if not o.startswith("run.threads=")]
    over += [f"run.name={t['name']}", f"run.out_dir={seq}", "run.progress=false"]
    print("train", shlex.quote(t["preset"]), " ".join(f"--set {shlex.quote(o)}" for o in over))
    run = seq / t["name"]
    print(f"eval {run} --episodes 200 --seed 0 --difficulty 1.0 --n-envs 8 --json {run}/final_eval.json")
PY
t3=$(date +%s)
while read -r line; do
  eval "$R $line" > /dev/null 2>> "$OUT/sequential.err"
done < "$OUT/sequential.cmds"
t4=$(date +%s)
for d in "$OUT"/sequential/*/; do
  echo "  one after another: $(basename "$d") success $($PY -c "import json,sys; print(json.load(open(sys.argv[1]))['success_rate'])" "$d/final_eval.json")"
done
sweep_s=$((t2 - t0)); seq_s=$((t4 - t3))
echo "sweep (2 sessions, incl. the interruption): $sweep_s s; one after another: $seq_s s; ratio (sweep / one after another) $($PY -c "print(f'{$sweep_s/$seq_s:.2f}')")"
