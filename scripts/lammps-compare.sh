#!/usr/bin/env bash
# disco and LAMMPS side by side on the same dense polydisperse packing, one core each,
# timed interleaved in one run (disco, LAMMPS, disco, LAMMPS, …): prints both rates, their
# medians and the ratio.
#
# disco prepares its benchmark packing (`disco bench`: thesis-like sizes, μ = 0.5, σn = −2e6,
# periodic) and writes it as a LAMMPS data file; LAMMPS (Debian's package, GRANULAR
# gran/hooke/history, installed here if missing) runs the same discs with the same time
# step, friction, global damping and skin (scripts/lammps/bench.in). LAMMPS has one normal
# stiffness for every pair: it gets disco's pair stiffness kn·r/(r_i + r_j) at the mean
# radius, so its packing settles by ~1e-4 of a radius and keeps its contacts (both
# coordinations are printed).
#
# Usage: scripts/lammps-compare.sh [DISCS] [ROUNDS]     (default 1000 discs, 5 rounds)
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-1000}
rounds=${2:-5}
steps=$(( 20000000 / n ))
[ "$steps" -lt 100 ] && steps=100
if ! command -v lmp >/dev/null 2>&1; then
  echo "LAMMPS (lmp) not found: installing Debian's package 'lammps'" >&2
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo=sudo
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends lammps
fi
case "$(lmp -h 2>/dev/null || true)" in
  *gran/hooke/history*) ;;
  *) echo "this lmp lacks the GRANULAR pair style gran/hooke/history" >&2; exit 1 ;;
esac
cargo build --release -q -p disco
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export OMP_NUM_THREADS=1
./target/release/disco bench --discs "$n" --cycles 1 --format json --write-lammps "$work/packing.data" > "$work/scene.json"
exec python3 - "$work" "$n" "$steps" "$rounds" <<'PY'
import json, re, statistics, subprocess, sys

work, n, steps, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
scene = json.load(open(f"{work}/scene.json"))
# Per-type radius from the data file (diameter column), for the damping scale and kn.
radius, radii = {}, []
atoms = False
for line in open(f"{work}/packing.data"):
    if line.startswith("Atoms"):
        atoms = True
        continue
    f = line.split()
    if atoms and len(f) == 7:
        radius[int(f[1])] = 0.5 * float(f[2])
        radii.append(0.5 * float(f[2]))
pi = 3.141592653589793
scale = " ".join(f"scale {t} {pi * r * r:.10g}" for t, r in sorted(radius.items()))
kn = scene["kn_r"] / (2 * statistics.mean(radii))
lmp_vars = {"datain": f"{work}/packing.data", "nsteps": steps, "kn": f"{kn:.10g}", "kt": f"{kn:.10g}",
            "mu": scene["mu"], "dt": f"{scene['dt']:.10g}", "alpha": f"{scene['alpha']:.10g}", "skin": scene["skin"], "scale": scale}

def disco():
    out = subprocess.run(["./target/release/disco", "bench", "--discs", str(n), "--cycles", str(steps), "--format", "json"],
                         check=True, capture_output=True, text=True).stdout
    j = json.loads(out)
    return j["disc_cycles_per_s"], j["coordination"]

def lammps(r):
    log = f"{work}/lmp_r{r}.log"
    cmd = ["lmp", "-nocite", "-screen", "none", "-log", log, "-in", "scripts/lammps/bench.in"]
    for k, v in lmp_vars.items():
        cmd += ["-var", k, str(v)]
    subprocess.run(cmd, check=True, capture_output=True)
    txt = open(log).read()
    m = re.search(r"Loop time of ([\d.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms", txt)
    loop, s, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3))
    z = [float(l.split()[-1]) for l in txt.splitlines() if re.match(r"^\s*\d+\s+\d+\s+\S+\s+\S+\s*$", l)]
    return atoms * s / loop, z[-1] if z else float("nan")

load = lambda: open("/proc/loadavg").read().split()[0]
print(f"{n} discs, {steps} steps per run, {rounds} rounds; load average {load()}")
print(f"{'round':>5} {'disco disc-cycles/s':>20} {'LAMMPS atom-steps/s':>20} {'ratio':>7}")
d, l = [], []
for r in range(rounds):
    (rd, zd), (rl, zl) = disco(), lammps(r)
    d.append(rd)
    l.append(rl)
    print(f"{r + 1:>5} {rd:>20.3e} {rl:>20.3e} {rd / rl:>7.2f}")
ratios = sorted(a / b for a, b in zip(d, l))
print(f"median: disco {statistics.median(d):.3e}, LAMMPS {statistics.median(l):.3e}; "
      f"disco / LAMMPS = {statistics.median(ratios):.2f} (pairwise, min {ratios[0]:.2f}, max {ratios[-1]:.2f})")
print(f"coordination at the end: disco {zd:.2f}, LAMMPS {zl:.2f}; load average {load()}")
PY
