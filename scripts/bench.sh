#!/usr/bin/env bash
# The engine's goal table: disc-cycles/s of dense thesis-like periodic samples of 1e3 to 1e6
# discs on 1 and 2 threads, medians of ROUNDS interleaved rounds, beside the goals; the time
# per phase of the cycle on 1 and 2 threads; two threads against one alternated inside one
# process (examples/cycles), at 1e5 and 1e6 discs; memory at 1e6 discs; and the check that a run
# of 1e5 discs (shaken, so that contacts slide and the neighbour list rebuilds) ends in the
# same bits on 1, 2 and 3 threads.
#
# Usage: scripts/bench.sh [ROUNDS]                       (default 3 rounds; about 5–8 minutes)
#        BASELINE=/path/to/other/disco scripts/bench.sh  (adds that build's rates, timed in the
#                                                         same rounds, and the ratio)
# The machine's load is printed: on a shared machine, compare builds in one run (BASELINE).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p disco
cargo build --release -q -p disco-dem --example cycles
rounds=${1:-3}
exec python3 - "$rounds" "${BASELINE:-}" <<'PY'
import json, os, statistics, subprocess, sys

rounds, baseline = int(sys.argv[1]), sys.argv[2]
new = "./target/release/disco"
builds = [("new", new)] + ([("baseline", baseline)] if baseline else [])
# (discs, threads, cycles): 4e7–1e8 disc-cycles per run (longer at 1e5 and 1e6, whose runs are
# short next to the machine's swings).
rows = [(1000, 1, 40000), (10000, 1, 4000), (100000, 1, 1000), (100000, 2, 1000), (1000000, 1, 60), (1000000, 2, 60)]

def bench(exe, n, t, c, *extra):
    out = subprocess.run([exe, "bench", "--discs", str(n), "--cycles", str(c), "--threads", str(t), "--format", "json", *extra],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)

def load():
    return open("/proc/loadavg").read().split()[0]

print(f"load average before: {load()}  ({os.cpu_count()} cores)")
rate = {}
for r in range(rounds):
    for n, t, c in rows:
        for name, exe in builds:
            j = bench(exe, n, t, c)
            rate.setdefault((name, n, t), []).append(j["disc_cycles_per_s"])
            if name == "new" and n == 1000000 and t == 1:
                mem = (j.get("peak_rss_mib"), j.get("state_bytes_per_disc"))
med = {k: statistics.median(v) for k, v in rate.items()}
spread = {k: (min(v), max(v)) for k, v in rate.items()}
base1 = med[("new", 1000, 1)]
goal = {
    (1000, 1): ("≥ 6.0e7", med[("new", 1000, 1)] >= 6e7),
    (100000, 1): ("≥ 0.8 × 1e3 rate", med[("new", 100000, 1)] >= 0.8 * base1),
    (1000000, 1): ("≥ 0.7 × 1e3 rate", med[("new", 1000000, 1)] >= 0.7 * base1),
}
# Two threads against one: the median of each round's ratio (the two runs follow each other,
# so a change of the machine's load between rounds does not enter a ratio).
paired = {}
for n in (100000, 1000000):
    ratios = [two / one for one, two in zip(rate[("new", n, 1)], rate[("new", n, 2)])]
    paired[n] = (statistics.median(ratios), min(ratios), max(ratios))
    goal[(n, 2)] = (f"≥ 1.8 × 1 thread (paired per round: {paired[n][0]:.2f}, {paired[n][1]:.2f}–{paired[n][2]:.2f})", paired[n][0] >= 1.8)
head = f"{'discs':>8} {'threads':>7} {'disc-cycles/s (median, min–max)':>34} {'vs 1e3':>7} {'vs 1 thr':>8}"
if baseline:
    head += f" {'baseline':>10} {'new/base':>8}"
print(head + "   goal")
for n, t, c in rows:
    m = med[("new", n, t)]
    lo, hi = spread[("new", n, t)]
    line = f"{n:>8} {t:>7} {m:>12.3e} ({lo:.2e}–{hi:.2e}) {m / base1:>7.2f} {m / med[('new', n, 1)]:>8.2f}"
    if baseline:
        b = med[("baseline", n, t)]
        line += f" {b:>10.3e} {m / b:>8.2f}"
    g = goal.get((n, t))
    if g:
        line += f"   {g[0]}: {'met' if g[1] else 'NOT met'}"
    print(line)
print(f"1e6 discs: peak memory {mem[0]:.0f} MiB (the process, preparation included); scene state {mem[1]:.0f} bytes per disc")

print("\nms per cycle by phase (one run each; with 2 threads 'forces' includes every block's finish, 'integrate' is ~0):")
for n, c in [(100000, 400), (1000000, 40)]:
    for t in (1, 2):
        p = bench(new, n, t, c, "--phases")["phases"]
        print(f"{n:>8} discs {t} thread(s): forces {p['forces_ms']:.3f}  integrate {p['integrate_ms']:.3f}  "
              f"checks {p['checks_ms']:.3f}  rebuild {p['rebuild_ms']:.3f}")

# One and two threads alternated inside one process on copies of one state, 9 rounds: the two
# runs of a round are a fraction of a second apart, so the host's swings enter a ratio less
# than between the processes above.
print("\ntwo threads against one, alternated in one process (examples/cycles N C 1,2, 9 rounds):")
alternated_same = True
for n, c in [(100000, 500), (1000000, 60)]:
    out = subprocess.run(["./target/release/examples/cycles", str(n), str(c), "1,2"], check=True, capture_output=True, text=True,
                         env={**os.environ, "DISCO_ROUNDS": "9"}).stdout
    lines = [l for l in out.splitlines() if l.startswith("2 threads") or l.startswith("state digests")]
    print(f"{n:>8} discs: " + "; ".join(lines))
    alternated_same &= any(l.startswith("state digests equal") for l in lines)

digests = {t: bench(new, 100000, t, 300, "--shake", "100") for t in (1, 2, 3)}
same = len({d["state_digest"] for d in digests.values()}) == 1
rebuilds = digests[1]["neighbor_rebuilds"]
print(f"\n1e5 discs shaken, 300 cycles ({rebuilds} neighbour rebuilds): state digests on 1, 2, 3 threads "
      f"{' '.join(d['state_digest'] for d in digests.values())}: {'bit-identical' if same else 'DIFFERENT'}")
print(f"load average after: {load()}")
sys.exit(0 if same and alternated_same else 1)
PY
