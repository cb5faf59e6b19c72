#!/usr/bin/env bash
# Engine throughput for N = 1e3, 1e4, 1e5 discs (dense thesis-like periodic samples), on 1 and
# 2 threads, with the cost per cycle and its log-log slope against N (1 = linear).
# Usage: scripts/bench.sh [cycles_for_1e3]   (larger N get proportionally fewer cycles)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p disco
c0=${1:-20000}
rows=()
printf '%8s %7s %8s %9s %14s %12s %9s\n' discs threads cycles wall_s disc_cycles/s ms/cycle contacts
for n in 1000 10000 100000; do
  cycles=$(( c0 * 1000 / n )); [ "$cycles" -lt 200 ] && cycles=200
  for t in 1 2; do
    [ "$n" -lt 100000 ] && [ "$t" -eq 2 ] && continue
    j=$(./target/release/disco bench --discs "$n" --cycles "$cycles" --threads "$t" --format json)
    python3 - "$j" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
print(f"{r['discs']:8d} {r['threads']:7d} {r['cycles']:8d} {r['wall_s']:9.3f} {r['disc_cycles_per_s']:14.3e} {1e3*r['wall_s']/r['cycles']:12.4f} {r['contacts']:9d}")
PY
    rows+=("$j")
  done
done
python3 - "${rows[@]}" <<'PY'
import json, math, sys
r = [json.loads(a) for a in sys.argv[1:]]
one = [x for x in r if x['threads'] == 1]
a, b = one[0], one[-1]
ca, cb = a['wall_s'] / a['cycles'], b['wall_s'] / b['cycles']
print(f"slope d log(cost/cycle) / d log N, 1e3 -> 1e5: {math.log(cb / ca) / math.log(b['discs'] / a['discs']):.3f}")
t2 = [x for x in r if x['threads'] == 2]
if t2:
    print(f"2 threads on {t2[0]['discs']} discs: {t2[0]['disc_cycles_per_s'] / b['disc_cycles_per_s']:.2f}x the 1-thread rate")
PY
