#!/usr/bin/env bash
# A campaign of N sweeps (14 flights each) with seeds 1..N, each sweep on
# every core (`hil sweep --jobs JOBS`), written to OUT/seed-K. Prints the
# flights flown, their simulated seconds and the wall time (run it under
# /usr/bin/time for the CPU time).
#   scripts/campaign.sh HIL N [JOBS] [OUT] [-- extra hil sweep options]
set -euo pipefail
hil=${1:?usage: campaign.sh HIL N [JOBS] [OUT]}
n=${2:?usage: campaign.sh HIL N [JOBS] [OUT]}
jobs=${3:-$(nproc)}
out=${4:-out/campaign}
shift $(( $# < 4 ? $# : 4 ))
[[ ${1:-} == -- ]] && shift
mkdir -p "$out"
start=$(date +%s.%N)
for seed in $(seq 1 "$n"); do
  rm -rf "$out/seed-$seed"
  "$hil" sweep --seed "$seed" --jobs "$jobs" --out "$out/seed-$seed" "$@" >/dev/null
done
end=$(date +%s.%N)
python3 - "$out" "$n" "$start" "$end" <<'PY'
import json, sys
out, n, t0, t1 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
runs = [r for k in range(1, n + 1) for r in json.load(open(f"{out}/seed-{k}/results.json"))]
sim = sum(r["sim_time"] for r in runs)
print(f"{len(runs)} flights, {sim:.0f} simulated s, {t1 - t0:.1f} s wall")
PY
