#!/usr/bin/env bash
# The speed/accuracy trade of --fidelity, measured: test 1003 (campaigns/pure-shear.toml) at
# draft, standard and reference fidelity, with the wall time and φ_max / φ_∞ of each.
# Usage: scripts/fidelity.sh [DB]   (default: a fresh file under target/)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p disco
db=${1:-target/fidelity.sqlite}
rm -rf "$db" "$db-wal" "$db-shm" "$db.d"
python3 - "$db" <<'PY'
import json, subprocess, sys, time
db = sys.argv[1]
disco = "target/release/disco"
def rows():
    out = subprocess.run([disco, "query", "--db", db, "friction-angles", "--format", "json"],
                         check=True, capture_output=True, text=True).stdout
    return {r["job"]: r for r in json.loads(out)}
seen = set()
print(f"{'fidelity':<10} {'wall_s':>7} {'phi_max':>8} {'phi_inf':>8} {'e_inf':>7} {'a_inf':>6} {'a_n_inf':>8}")
for fid in ["draft", "standard", "reference"]:
    t = time.time()
    subprocess.run([disco, "run", "campaigns/pure-shear.toml", "--db", db, "--fidelity", fid,
                    "--workers", "1"], check=True, stderr=subprocess.DEVNULL)
    wall = time.time() - t
    new = [r for j, r in rows().items() if j not in seen]
    seen |= {r["job"] for r in new}
    r = new[0]
    f = lambda k, p: "-" if r[k] is None else f"{r[k]:.{p}f}"
    print(f"{fid:<10} {wall:7.1f} {f('phi_max_deg', 2):>8} {f('phi_inf_deg', 2):>8} "
          f"{f('e_inf', 4):>7} {f('a_inf', 3):>6} {f('a_n_inf', 3):>8}")
PY
