#!/usr/bin/env bash
# The Slurm backend's "done when": campaigns/smoke.toml submitted with --backend slurm to the
# cluster (e.g. the local one, scripts/local-slurm/start.sh) finishes both jobs with extracts
# bit-identical to a local `disco run`; prints submit-to-done time and the local run's.
#     bash scripts/slurm-smoke.sh            # uses target/release/disco (built if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
[[ -x target/release/disco ]] || cargo build --release
D=$PWD/target/release/disco
W=$(mktemp -d /tmp/disco-slurm-smoke.XXXXXX)
trap 'rm -rf "$W"' EXIT
cp campaigns/smoke.toml "$W/"
cd "$W"

t0=$EPOCHREALTIME
"$D" submit smoke.toml --db slurm.sqlite --backend slurm --run-dir "$W/run"
until "$D" status --db slurm.sqlite --format json | python3 -c '
import json, sys
rows = json.load(sys.stdin)
bad = [r for r in rows if r["status"] in ("failed", "cancelled", "interrupted")]
if bad: sys.exit("jobs did not finish: %s" % bad)
sys.exit(0 if all(r["status"] == "done" for r in rows) else 1)'; do
  sleep 0.5
done
t1=$EPOCHREALTIME
"$D" status --db slurm.sqlite
"$D" run smoke.toml --db local.sqlite
t2=$EPOCHREALTIME

same=0
for job in $("$D" status --db local.sqlite --format csv | tail -n +2 | cut -d, -f1); do
  "$D" query --db slurm.sqlite extracts --job "$job" --format json >"s-$job.json"
  "$D" query --db local.sqlite extracts --job "$job" --format json >"l-$job.json"
  if cmp -s "s-$job.json" "l-$job.json"; then
    same=$((same + 1)); echo "job $job: $(python3 -c "import json;print(len(json.load(open('s-$job.json'))))" ) extracts, identical to the local run"
  else
    echo "job $job: extracts DIFFER from the local run"; exit 1
  fi
done
awk -v a="$t0" -v b="$t1" -v c="$t2" -v n="$same" \
  'BEGIN { printf "slurm: submit to done %.1f s; local disco run %.1f s; %d jobs bit-identical\n", b - a, c - b, n }'
