#!/usr/bin/env bash
# Run the whole Table 5.1 campaign on this machine, killed with SIGKILL after KILL_AFTER seconds
# (default 90) and then resumed, and print the wall times and the friction-angle table.
# Usage: scripts/table-5-1.sh [DB] [KILL_AFTER]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p disco
db=${1:-target/t51.sqlite}
kill_after=${2:-90}
rm -rf "$db" "$db-wal" "$db-shm" "$db.d"
d=target/release/disco
s=$(date +%s.%N)
$d run campaigns/table-5-1.toml --db "$db" 2>/dev/null &
pid=$!
sleep "$kill_after"
kill -9 "$pid" 2>/dev/null || true
wait "$pid" 2>/dev/null || true
m=$(date +%s.%N)
echo "after the kill:"; $d status --db "$db" --format table | awk 'NR > 2 {print $2}' | sort | uniq -c
$d run campaigns/table-5-1.toml --db "$db" 2>/dev/null
e=$(date +%s.%N)
python3 -c "print('killed at %.1f s, resumed run %.1f s, total %.1f s' % ($m - $s, $e - $m, $e - $s))"
$d query --db "$db" friction-angles --format table
