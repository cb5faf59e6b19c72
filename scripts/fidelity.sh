#!/usr/bin/env bash
# The speed/accuracy trade of --fidelity, measured: test 1003 (pure shear, μ = 0.5) at draft,
# standard and reference fidelity on three samples (campaigns/fidelity.toml). Prints, per
# fidelity, the loading's cycles and wall time per job (one worker each, from the job logs;
# sample preparation excluded) and φ_max, φ at εt = 10% and e at 10%, each as the mean over
# the samples and as the mean paired difference from the reference run on the same sample,
# against the sample-to-sample spread (standard deviation across samples).
# Usage: scripts/fidelity.sh [DB] [WORKERS]   (default: a fresh file under target/, 2 workers)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p disco
db=${1:-target/fidelity.sqlite}
workers=${2:-2}
rm -rf "$db" "$db-wal" "$db-shm" "$db.d"
d=target/release/disco
s=$(date +%s.%N)
$d run campaigns/fidelity.toml --db "$db" --workers "$workers" 2>/dev/null
e=$(date +%s.%N)
python3 - "$db" "$d" <<'PY'
import json, math, re, subprocess, sys
db, disco = sys.argv[1], sys.argv[2]
def q(*args):
    return json.loads(subprocess.run([disco, *args, "--format", "json"], check=True,
                                     capture_output=True, text=True).stdout)
jobs = {r["job"]: r for r in q("check", "campaigns/fidelity.toml")}
phi = {r["job"]: r for r in q("query", "--db", db, "friction-angles")}
rows = {}
for j, p in jobs.items():
    ex = q("query", "--db", db, "extracts", "--job", j)
    last = ex[-1]
    log = open(f"{db}.d/logs/{j}.log").read()
    m = re.search(r"loading finished cycles=(\d+) wall_s=([0-9.]+)", log)
    rows[(p["fidelity"], p["sample_seed"])] = dict(
        phi_max=phi[j]["phi_max_deg"], eps_t=last["eps_t"],
        phi_end=math.degrees(math.asin(abs(last["sigma_t"] / last["sigma_n"]))),
        e_end=last["void_ratio"], cycles=int(m.group(1)), wall=float(m.group(2)))
seeds = sorted({k[1] for k in rows})
def stats(xs):
    mu = sum(xs) / len(xs)
    sd = math.sqrt(sum((x - mu) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else float("nan")
    return mu, sd
print(f"{len(seeds)} samples (seeds {seeds}); mean ± sd across samples; Δ = paired difference from reference")
print(f"{'fidelity':<10} {'cycles':>8} {'wall_s':>7} {'phi_max':>14} {'Δphi_max':>14} {'phi_10%':>14} {'Δphi_10%':>14} {'e_10%':>16} {'Δe_10%':>16}")
for fid in ["draft", "standard", "reference"]:
    r = [rows[(fid, s)] for s in seeds]
    ref = [rows[("reference", s)] for s in seeds]
    cyc = stats([x["cycles"] for x in r])[0]
    wall = stats([x["wall"] for x in r])[0]
    out = [f"{fid:<10} {cyc:8.0f} {wall:7.1f}"]
    for k, p in [("phi_max", 2), ("phi_end", 2), ("e_end", 4)]:
        mu, sd = stats([x[k] for x in r])
        dmu, dsd = stats([x[k] - y[k] for x, y in zip(r, ref)])
        w = 16 if k == "e_end" else 14
        out.append(f"{f'{mu:.{p}f} ± {sd:.{p}f}':>{w}} {f'{dmu:+.{p}f} ± {dsd:.{p}f}':>{w}}")
    print(" ".join(out))
PY
python3 -c "print('campaign wall time %.1f s with $workers workers (3 sample preparations included)' % ($e - $s))"
