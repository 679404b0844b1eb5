#!/usr/bin/env bash
# `aip cell` at increasing time scales: does it still reproduce the same Table 1, and how long
# does it take? One line per run: fidelity, time scale, wall time (baseline + anticipative),
# the anticipative waits and reductions per part type, mismatches.
#
# usage: scripts/time-scale-study.sh [FIDELITY] [SCALE...]     e.g. physics 10 20 40
set -euo pipefail
cd "$(dirname "$0")/.."
fidelity=${1:-physics}
shift || true
scales=${*:-10 20 40}
cargo build --release -q -p aip
out=$(mktemp -d)
printf "%-9s %6s %8s %11s %11s %8s %8s %5s\n" fidelity scale wall_s plate_wait screw_wait plate screw mism
for x in $scales; do
    start=$(date +%s.%N)
    target/release/aip cell --user 19 --fidelity "$fidelity" --time-scale "$x" --no-record --summary "$out/$x.json" > "$out/$x.log" 2>&1 || { echo "time scale $x: failed (see $out/$x.log)"; continue; }
    end=$(date +%s.%N)
    python3 - "$out/$x.json" "$fidelity" "$x" "$start" "$end" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
p, c = s["per_type"]["plate"], s["per_type"]["screw"]
wall = float(sys.argv[5]) - float(sys.argv[4])
print(f"{sys.argv[2]:<9} {sys.argv[3]:>6} {wall:>8.1f} {p['wait_s']:>11.2f} {c['wait_s']:>11.2f} {100*p['reduction']:>7.1f}% {100*c['reduction']:>7.1f}% {s['mismatches']:>5}")
PY
done
