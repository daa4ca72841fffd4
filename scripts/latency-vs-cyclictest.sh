#!/usr/bin/env bash
# Wake-up latency of the gateway's real-time loop against cyclictest, run
# side by side on the same host at the same rate (250 Hz = 4000 µs) and
# priority. Needs rt-tests (apt-get install rt-tests) and root for SCHED_FIFO.
#   scripts/latency-vs-cyclictest.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-30}
hil=target/release/hil
[ -x "$hil" ] || cargo build --release -p gateway --bin hil
command -v cyclictest >/dev/null || { echo "cyclictest missing: apt-get install rt-tests" >&2; exit 2; }
tmp=$(mktemp -d)
cyclictest -m -p 80 -i 4000 -D "$secs" -q -h 100000 > "$tmp/cyclictest.txt" &
ct=$!
"$hil" latency --seconds "$secs" --rate 250 --priority 80 --json > "$tmp/hil.json"
wait "$ct"
python3 - "$tmp/cyclictest.txt" "$tmp/hil.json" <<'PY'
import json, sys
hist = {}
for line in open(sys.argv[1]):
    if line.startswith('#') or not line.strip():
        continue
    parts = line.split()
    if len(parts) >= 2 and parts[0].isdigit():
        hist[int(parts[0])] = hist.get(int(parts[0]), 0) + int(parts[1])
n = sum(hist.values())
def q(p):
    acc, target = 0, p * n
    for us in sorted(hist):
        acc += hist[us]
        if acc >= target:
            return us
    return max(hist) if hist else float('nan')
mx = max((us for us, c in hist.items() if c), default=float('nan'))
h = json.load(open(sys.argv[2]))['wake']
print(f"cyclictest: {n} samples, p50 {q(0.5)} us, p99 {q(0.99)} us, max {mx} us")
print(f"hil loop:   {h['n']} samples, p50 {h['p50_us']:.0f} us, p99 {h['p99_us']:.0f} us, max {h['max_us']:.0f} us")
print(f"ratio of p99s (hil / cyclictest): {h['p99_us'] / max(q(0.99), 1):.2f}")
PY
rm -rf "$tmp"
