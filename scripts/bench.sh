#!/usr/bin/env bash
# Every benchmark next to its anchor, in one run, and docs/performance.md written from it.
#
#   scripts/bench.sh                 refuses on a busy machine (1-min load above AIP_BENCH_MAX_LOAD,
#                                    default 0.5), runs everything, writes docs/performance.md
#   scripts/bench.sh --force         runs anyway on a busy machine (the report says so)
#   scripts/bench.sh --out FILE      writes FILE instead
#   scripts/bench.sh --check         builds the benches and checks the anchors' tools, runs nothing
#   scripts/bench.sh --check --profile dev   the same with the test build's profile (what CI does)
#
# Anchors (independent tools, measured in the same run; a missing one is reported, not faked):
#   eq. (1) lookup      numpy's vectorised Hamming scan   (pip install numpy)
#   eq. (4)-(7)         movement_primitives's ProMP       (pip install numpy movement_primitives==0.9.1)
#   physics             pybullet on its own iiwa URDF     (pip install pybullet==3.2.7)
#   zenoh latency       a bare zenoh ping-pong, same topology, in the latency bench itself
#   recording           (no anchor: messages/s and MB/s of one assembly, and the file's size)
set -euo pipefail
cd "$(dirname "$0")/.."

out=docs/performance.md
force=0
check=0
profile=bench
while [ $# -gt 0 ]; do
  case "$1" in
    --force) force=1; shift ;;
    --out) out=$2; shift 2 ;;
    --check) check=1; shift ;;
    --profile) profile=$2; shift 2 ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    *) echo "bench.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
max_load=${AIP_BENCH_MAX_LOAD:-0.5}
load() { cut -d' ' -f1 /proc/loadavg; }
busy() { awk -v l="$(load)" -v m="$max_load" 'BEGIN { exit !(l > m) }'; }
py_has() { python3 -c "import $1" >/dev/null 2>&1; }
# the processor behind a generic model name (a cloud host's "AMD EPYC"): family, model, the
# microarchitecture where the family says it, and the vector units the maths can use
cpu_kind() {
  local fam mod uarch="" isa
  fam=$(sed -n 's/^cpu family\s*: //p' /proc/cpuinfo | head -1)
  mod=$(sed -n 's/^model\s*: //p' /proc/cpuinfo | head -1)
  if grep -q -m1 AuthenticAMD /proc/cpuinfo; then
    case "$fam" in 23) uarch=", Zen or Zen 2" ;; 25) uarch=", Zen 3 or Zen 4" ;; 26) uarch=", Zen 5" ;; esac
  fi
  isa=$(grep -m1 '^flags' /proc/cpuinfo | grep -o -w -E 'avx2|avx512f' | sort -u | tr '\n' ' ' | sed 's/ $//; s/avx512f/AVX-512/; s/avx2/AVX2/')
  echo "family ${fam:-?} model ${mod:-?}${uarch}; ${isa:-no AVX2}"
}

echo "== building the benchmarks (profile $profile)"
# each bench is built as it will be run (per package: a workspace-wide build unifies other
# features, and the run would rebuild them while the machine should be quiet)
benches=(aip-core:lookup aip-core:ipromp aip-cell:handover aip-arm-sim:rtf aip-eval:latency aip-eval:record aip-eval:render)
if [ "$check" = 1 ]; then
  # only whether they build: once, workspace-wide, with the features the test build unified
  # (reusing what `cargo test --workspace` compiled; per package would rebuild zenoh and more)
  args=()
  for pb in "${benches[@]}"; do args+=(--bench "${pb##*:}"); done
  cargo bench --quiet --no-run --profile "$profile" --workspace "${args[@]}"
  benches=()
fi
for pb in "${benches[@]}"; do
  if ! cargo bench --quiet --no-run --profile "$profile" -p "${pb%%:*}" --bench "${pb##*:}" 2>/tmp/aip-bench-build.$$; then
    cat /tmp/aip-bench-build.$$ >&2; rm -f /tmp/aip-bench-build.$$
    echo "bench.sh: the benchmark ${pb} does not build" >&2; exit 1
  fi
  rm -f /tmp/aip-bench-build.$$
done
for m in numpy movement_primitives pybullet; do
  if py_has "$m"; then echo "   python: $m found"; else echo "   python: $m missing: its anchor will be reported as not measured"; fi
done
if [ "$check" = 1 ]; then
  bash -n "$0"
  python3 -m py_compile scripts/anchors/numpy_lookup.py scripts/anchors/mp_condition.py scripts/recording_sizes.py scripts/linear_floor.py scripts/reach_floor.py
  echo "== check done: the benchmarks build and the scripts parse"
  exit 0
fi

# a build just ended: let the load average settle before judging the machine
for _ in $(seq 1 30); do busy || break; sleep 10; done
start_load=$(load)
forced=""
if busy; then
  if [ "$force" = 0 ]; then
    echo "bench.sh: the machine is busy (1-min load $(load) > $max_load): figures would be off by up to 2x on 2 cores." >&2
    echo "          Stop what runs (uptime, top) and run again, or pass --force to measure anyway." >&2
    exit 3
  fi
  forced="yes (load $start_load > $max_load)"
  echo "WARNING: measuring on a busy machine (load $start_load): the figures are flagged in the report" >&2
fi

# whether the tree differs from its commit, judged now (the report itself is written into it)
dirty=$(git diff --quiet 2>/dev/null || echo ' (with uncommitted changes)')
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
declare -A loads
step() { # name, command...: runs it, logs to $tmp/name, notes the load before
  local name=$1; shift
  loads[$name]=$(load)
  echo "== $name (load ${loads[$name]})"
  "$@" > "$tmp/$name" 2>"$tmp/$name.err" || { echo "   failed: see below"; tail -5 "$tmp/$name.err"; }
  grep -v '^$' "$tmp/$name" | sed 's/^/   /' | head -30
}
crit() { # criterion median (ns) of a bench id
  python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["median"]["point_estimate"])' "target/criterion/$1/new/estimates.json" 2>/dev/null || echo nan
}

step lookup cargo bench --quiet --profile "$profile" -p aip-core --bench lookup -- "lookup_1M_x_17/predict_K10|lookup_1M_x_17/forecast_K10"
py_has numpy && step numpy python3 scripts/anchors/numpy_lookup.py
step ipromp cargo bench --quiet --profile "$profile" -p aip-core --bench ipromp -- "recognize_2_and_condition_mean_30obs|phase_recognize_2_and_condition_mean_30obs|phase_update_one_sample|robot_mean_161_steps"
py_has movement_primitives && step mp python3 scripts/anchors/mp_condition.py
step handover cargo bench --quiet --profile "$profile" -p aip-cell --bench handover -- "handover_ik_end_161_steps"
step physics cargo bench --quiet --profile "$profile" -p aip-arm-sim --bench rtf
step latency cargo bench --quiet --profile "$profile" -p aip-eval --bench latency -- --handovers 3
step record cargo bench --quiet --profile "$profile" -p aip-eval --bench record -- --reps 5
end_load=$(load)

# the figures
ms() { awk -v ns="$1" 'BEGIN { if (ns == "nan") print "nan"; else printf "%.3f", ns / 1e6 }'; }
us() { awk -v ns="$1" 'BEGIN { if (ns == "nan") print "nan"; else printf "%.1f", ns / 1e3 }'; }
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { if (a == "nan" || b == "nan" || a == "" || b == "" || b == 0) print "n/a"; else printf "%.2f", a / b }'; }
lookup_ms=$(ms "$(crit lookup_1M_x_17/predict_K10)")
forecast_ms=$(ms "$(crit lookup_1M_x_17/forecast_K10)")
numpy_ms=$(awk '/^numpy_lookup_ms/ {print $2}' "$tmp/numpy" 2>/dev/null || true)
ip_us=$(us "$(crit recognize_2_and_condition_mean_30obs)")
phase_us=$(us "$(crit phase_recognize_2_and_condition_mean_30obs)")
phase_upd_us=$(us "$(crit phase_update_one_sample_2_interactions_15_candidates)")
phase_on_us=$(us "$(crit phase_recognize_2_and_condition_mean_30obs_3_onsets)")
phase_upd_on_us=$(us "$(crit phase_update_one_sample_2_interactions_15_candidates_3_onsets)")
robot_mean_us=$(us "$(crit robot_mean_161_steps)")
shipped_k=$(awk '/^shipped_k / {print $2}' "$tmp/ipromp" 2>/dev/null || true)
shipped_k=${shipped_k:-?}
phase_k_us=$(us "$(crit shipped_k_phase_recognize_2_and_condition_mean_30obs)")
phase_upd_k_us=$(us "$(crit shipped_k_phase_update_one_sample_2_interactions_15_candidates)")
handover_ik_us=$(us "$(crit handover_ik_end_161_steps)")
mp_ms=$(awk '/^mp_condition_ms/ {print $2}' "$tmp/mp" 2>/dev/null || true)
mp_us=$(awk -v m="${mp_ms:-nan}" 'BEGIN { if (m == "nan") print "nan"; else printf "%.1f", m * 1e3 }')
arm_us=$(awk '/lwr4_hand/ {print $(NF-4)}' "$tmp/physics")
pyb_us=$(awk '/^pybullet/ {print $(NF-4)}' "$tmp/physics")
iiwa_us=$(awk '/same kuka_iiwa/ {print $(NF-4)}' "$tmp/physics")
world_us=$(awk '/world, Physics/ {print $(NF-4)}' "$tmp/physics")
lat_line=$(grep '^wrist sample' "$tmp/latency" || true)
anchor_line=$(grep '^anchor' "$tmp/latency" || true)
pick() { echo "$1" | awk -v k="$2" '{ for (i = 1; i < NF; i++) if ($i == k) { print $(i + 1); exit } }'; }
ping_p50=$(pick "$anchor_line" p50); ping_p99=$(pick "$anchor_line" p99)
lat_p50=$(pick "$lat_line" p50); lat_p99=$(pick "$lat_line" p99)
rec_line=$(grep '^record' "$tmp/record" || true)
rec_rate=$(echo "$rec_line" | sed -n 's/.* \([0-9.]*\) messages\/s.*/\1/p')
rec_mbs=$(echo "$rec_line" | sed -n 's/.* \([0-9.]*\) MB\/s in.*/\1/p')
rec_file=$(echo "$rec_line" | sed -n 's/.*file \([0-9.]*\) MB.*/\1/p')
yes_no() { awk -v v="$1" -v g="$2" -v dir="$3" 'BEGIN { if (v == "" || v == "nan" || v == "n/a") print "not measured"; else if ((dir == "le" && v + 0 <= g + 0) || (dir == "ge" && v + 0 >= g + 0)) print "yes"; else print "**no**" }'; }

r_lookup=$(ratio "$numpy_ms" "$lookup_ms")
r_ip=$(ratio "$mp_us" "$ip_us")
# the median of the per-round ratios (the two alternated) where the bench prints them
r_phys=$(sed -n 's/.*pybullet \/ aip, per round: .*; median \([0-9.]*\)$/\1/p' "$tmp/physics")
[ -n "$r_phys" ] || r_phys=$(ratio "$pyb_us" "$iiwa_us")
r_lat=$(ratio "$lat_p50" "$ping_p50")
r_lat99=$(ratio "$lat_p99" "$ping_p99")

{
  echo "# Performance"
  echo
  echo "Written by \`scripts/bench.sh\` on $(date -u '+%Y-%m-%d %H:%M UTC'), commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)${dirty}."
  echo "Machine: $(nproc) cores, $(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo), $(sed -n 's/^model name\s*: //p' /proc/cpuinfo | head -1) ($(cpu_kind))."
  echo "Hosts of one name differ: figures from another host are comparable through the anchors' ratios, not by themselves."
  echo "1-min load average: $start_load at the start, $end_load at the end$( [ -n "$forced" ] && echo "; **measured on a busy machine ($forced): these figures may be off by up to 2x**")."
  echo
  echo "Every figure is a median; each anchor ran in the same run as the figure beside it. Run"
  echo "\`scripts/bench.sh\` again on a quiet machine to refresh this page (it refuses above load $max_load)."
  echo
  echo "| what | aip | anchor | ratio (anchor / aip) | goal (#14) | met | load |"
  echo "|---|---|---|---|---|---|---|"
  echo "| eq. (1), 1,000,000 x 17, K = 10 | ${lookup_ms} ms | numpy Hamming scan ${numpy_ms:-not measured} ms | ${r_lookup} | <= 1 ms, >= 30x | $(yes_no "$lookup_ms" 1 le), $(yes_no "$r_lookup" 30 ge) | ${loads[lookup]} |"
  echo "| the forecast (P(next part), aip_core::forecast), 1,000,000 x 17, K = 10 | ${forecast_ms} ms | | | (#13: <= 5 ms) | $(yes_no "$forecast_ms" 5 le) | ${loads[lookup]} |"
  echo "| IP recognition + conditioning (2 interactions, 30 samples, 3 + 7 DoF, K = 20) | ${ip_us} us | movement_primitives conditioning alone ${mp_us} us | ${r_ip} | <= 35 us, >= 50x | $(yes_no "$ip_us" 35 le), $(yes_no "$r_ip" 50 ge) | ${loads[ipromp]} |"
  echo "| the same with phase estimation (15 candidate durations per interaction), batch | ${phase_us} us | | | (#12: <= 250 us) | $(yes_no "$phase_us" 250 le) | ${loads[ipromp]} |"
  echo "| phase estimation, one wrist sample folded into both interactions' trackers | ${phase_upd_us} us | | | (#12: <= 25 us) | $(yes_no "$phase_upd_us" 25 le) | ${loads[ipromp]} |"
  echo "| the same by 3 candidate onsets (\`--onset-candidates 3\`), batch | ${phase_on_us} us | | | (#12: <= 250 us) | $(yes_no "$phase_on_us" 250 le) | ${loads[ipromp]} |"
  echo "| the same by 3 candidate onsets, one wrist sample | ${phase_upd_on_us} us | | | (#12: <= 25 us) | $(yes_no "$phase_upd_on_us" 25 le) | ${loads[ipromp]} |"
  echo "| phase estimation with the shipped primitives' K = ${shipped_k} (\`aip train\`'s default), batch | ${phase_k_us} us | | | (#12: <= 250 us) | $(yes_no "$phase_k_us" 250 le) | ${loads[ipromp]} |"
  echo "| the same, one wrist sample folded into both interactions' trackers | ${phase_upd_k_us} us | | | (#12: <= 25 us) | $(yes_no "$phase_upd_k_us" 25 le) | ${loads[ipromp]} |"
  echo "| eq. (3): the robot's posterior-mean trajectory, 161 steps (what the executive computes per handover revision) | ${robot_mean_us} us | | | | | ${loads[ipromp]} |"
  echo "| its end on IK of the predicted handover point (\`handover_ik\`, per revision: the wrist at phase 1, IK from eq. (7)'s end, the blend over 161 steps) | ${handover_ik_us} us | | | | | ${loads[handover]} |"
  echo "| physics step, 1 kHz, pybullet's kuka_iiwa URDF (both the median of alternated rounds; the ratio, the median of the rounds' ratios) | ${iiwa_us} us | pybullet 3.2.7, same URDF ${pyb_us:-not measured} us | ${r_phys} | ratio >= 1.0 | $(yes_no "$r_phys" 1.0 ge) | ${loads[physics]} |"
  echo "| physics step, our arm + 5-finger hand | ${arm_us} us | | | <= 20 us | $(yes_no "$arm_us" 20 le) | ${loads[physics]} |"
  echo "| the whole simulated world (arm, hand, table, 17 parts, human), physics, as the cell steps it (a still arm's steps skipped) | ${world_us} us | | | | | ${loads[physics]} |"
  echo "| wrist sample -> revised trajectory at the arm, zenoh loopback, p50 | ${lat_p50} ms | bare zenoh round trip p50 ${ping_p50} ms | aip is ${r_lat}x the floor | <= 0.25 ms | $(yes_no "$lat_p50" 0.25 le) | ${loads[latency]} |"
  echo "| the same, p99 | ${lat_p99} ms | bare zenoh round trip p99 ${ping_p99} ms | aip is ${r_lat99}x the floor | <= 0.5 ms | $(yes_no "$lat_p99" 0.5 le) | ${loads[latency]} |"
  echo "| recording one assembly (kinematic, in process, without the viz/* scene) | ${rec_rate} messages/s, ${rec_mbs} MB/s | | | | | ${loads[record]} |"
  echo "| that assembly's MCAP | ${rec_file} MB | | | <= 8 MB (for \`aip cell\`'s physics run: see README) | $(yes_no "$rec_file" 8 le) | ${loads[record]} |"
  echo
  echo "## What each bench printed"
  for n in lookup numpy ipromp mp handover physics latency record; do
    [ -s "$tmp/$n" ] || continue
    echo
    echo "### $n (load ${loads[$n]})"
    echo
    echo '```'
    grep -v '^$' "$tmp/$n" | grep -v -E '^(Benchmarking|Found [0-9]+ outliers|  [0-9]+ \(|Gnuplot)' | head -40
    echo '```'
  done
  echo
  echo "## How to read and reproduce"
  echo
  echo "- \`scripts/bench.sh\`: everything (about 10 minutes after the release build)."
  echo "- eq. (1): \`cargo bench -p aip-core --bench lookup\`; anchor \`python3 scripts/anchors/numpy_lookup.py\`."
  echo "- eq. (4)-(7): \`cargo bench -p aip-core --bench ipromp\`; anchor \`python3 scripts/anchors/mp_condition.py\`."
  echo "- physics: \`cargo bench -p aip-arm-sim --bench rtf\` (pybullet in the same run when installed, alternated with ours on its URDF round by round)."
  echo "- latency: \`cargo bench -p aip-eval --bench latency\` (the ping-pong anchor first, same run)."
  echo "- recording: \`cargo bench -p aip-eval --bench record\` (bytes per key as recorded)."
  echo "- The main job's wall time is measured by running it (README): it is not part of this script."
} > "$out"
echo "== wrote $out (load $start_load -> $end_load)"
