#!/usr/bin/env bash
# The extremes matrix, long version (issue 10): every case of
# crates/runner/tests/support/extremes.rs — the quick ones run in CI as
# crates/runner/tests/extremes.rs — printed as a Markdown table, case → outcome.
#
#   scripts/extremes.sh [FILE.md]        # default extremes.md; progress on stderr
#   scripts/extremes.sh --quick          # the CI cases only
#   scripts/extremes.sh --only TEXT      # the cases whose group or name contains TEXT
#   scripts/extremes.sh --limit SECONDS  # wall-time limit of one case (default 1800)
#   scripts/extremes.sh --seed S         # campaign seed of the job cases (default 3)
#   EXTREMES_TRACE=1 scripts/extremes.sh # also σn's error at every extract, on stderr
#
# Takes about 33 minutes on one core (124 cases; preparing 10 000 discs and the stiffest samples dominates).
set -euo pipefail
cd "$(dirname "$0")/.."
out=extremes.md
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --only|--limit|--seed) args+=("$1" "${2:?$1 needs a value}"); shift 2 ;;
    --*) args+=("$1"); shift ;;
    *) out="$1"; shift ;;
  esac
done
cargo build --release -p disco-runner --example extremes
start=$(date +%s)
status=0
nice -n 10 target/release/examples/extremes "${args[@]}" > "$out" || status=$?
echo "wrote $out in $(( $(date +%s) - start )) s ($(grep -c '✗' "$out" || true) cases not as expected)" >&2
exit $status
