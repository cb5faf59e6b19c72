#!/usr/bin/env bash
# The convergence study of issue 9: run campaigns/tradeoff.toml (every job sheared to εt = 30%)
# into DB, then print its table (Markdown, as in docs/numerics.md), write the cost-against-error
# plot and say how long it took. Checkpoints make it resumable: run it again on the same DB after
# an interruption and it continues. --quick runs campaigns/tradeoff-quick.toml (200 discs, to 4%,
# about half a minute) to check the machinery; its numbers say nothing about convergence.
# Usage: scripts/tradeoff.sh [--quick] [DB] [WORKERS]
#   default DB: target/tradeoff.sqlite (quick: target/tradeoff-quick.sqlite), 2 workers;
#   DISCO=path/to/disco uses that binary instead of building target/release/disco (the tests
#   run the quick mode this way).
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
if [[ "${1:-}" == "--quick" ]]; then quick=1; shift; fi
if (( quick )); then
  campaign=campaigns/tradeoff-quick.toml; db=${1:-target/tradeoff-quick.sqlite}; late=0.02,0.04
  quantities=phi_max,phi_late,e_late
else
  campaign=campaigns/tradeoff.toml; db=${1:-target/tradeoff.sqlite}; late=0.2,0.3
  quantities=phi_max,phi_inf,gamma_inf,e_inf,phi_late,gamma_late,e_late,a_late
fi
workers=${2:-2}
d=${DISCO:-}
if [[ -z "$d" ]]; then
  cargo build --release -q -p disco
  d=target/release/disco
fi
s=$(date +%s)
nice -n 10 $d run "$campaign" --db "$db" --workers "$workers"
e=$(date +%s)
plot="${db%.sqlite}.svg"
$d tradeoff --db "$db" --format markdown --quantities "$quantities" --late "$late" --plot "$plot"
echo
echo "this run: $((e - s)) s with $workers workers ($campaign into $db); plot: $plot"
