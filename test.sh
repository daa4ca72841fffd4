#!/usr/bin/env bash
# The single entry point for every test of the project (what CI runs).
#  1. unit, property, no-allocation and closed-loop tests with cargo-nextest
#     (the test profile is optimised, see Cargo.toml);
#  2. the vcan suite (tests/tests/vcan.rs): real `hil plant` and
#     `hil gateway` processes over SocketCAN. It runs natively where vcan0
#     exists, and otherwise inside a QEMU guest booted from Debian's kernel
#     (scripts/vcan-guest.sh; needs qemu-system-x86, cpio, busybox-static).
set -euo pipefail
cd "$(dirname "$0")"

# What a fresh machine lacks: cargo-nextest, and (for the guest route of
# the vcan suite) QEMU, cpio, busybox and iproute2. As root they are
# installed; otherwise the exact command is printed and the run stops.
if ! command -v cargo-nextest >/dev/null 2>&1; then
  echo "test.sh: installing cargo-nextest (cargo install --locked cargo-nextest)"
  cargo install --locked cargo-nextest
fi
# A real one-node Slurm for the campaign test (gateway/tests/montecarlo.rs,
# tests/slurm/cluster.sh): installed as root, else that test is skipped
# with the command printed.
if ! command -v slurmctld >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "test.sh: installing slurmctld slurmd slurm-client munge for the Slurm test"
  DEBIAN_FRONTEND=noninteractive apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
fi
if [ ! -e /sys/class/net/vcan0 ]; then
  missing=()
  command -v qemu-system-x86_64 >/dev/null 2>&1 || missing+=(qemu-system-x86)
  command -v cpio >/dev/null 2>&1 || missing+=(cpio)
  command -v busybox >/dev/null 2>&1 || missing+=(busybox-static)
  command -v ip >/dev/null 2>&1 || missing+=(iproute2)
  if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      echo "test.sh: installing ${missing[*]} for the vcan guest"
      DEBIAN_FRONTEND=noninteractive apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
      echo "test.sh: the vcan suite needs ${missing[*]} on this host (no vcan0 here)." >&2
      echo "  run: sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
      echo "  or create vcan0 with: sudo ./vcan-setup.sh" >&2
      exit 2
    fi
  fi
fi

# The reference implementations the codecs and logs are tested against,
# in a virtual environment of their own: pydronecan (PyPI `dronecan`),
# frame for frame (dronecan/tests/pydronecan.rs); pyulog, which loads a
# flight's ULog as Flight Review does (tests/tests/flight_review.rs);
# pymavlink, which parses the MAVLink telemetry (gateway/tests/mavlink.rs);
# PyYAML, which reads the Kubernetes manifests (gateway/tests/montecarlo.rs);
# Flight Review's own plotting code, run on our ULog files.
# PX4 Flight Review's plotting (tests/tests/flight_review.rs) needs its own
# requirements (its app/requirements.txt without the development tools).
pyenv=target/pyenv
pydeps=('dronecan==1.0.27' 'pyulog==1.3.0' 'pymavlink==2.4.50' 'PyYAML==6.0.2'
  'bokeh==3.8.2' 'jinja2' 'scipy>=1.8.1' 'pyfftw' 'simplekml' 'smopy' 'requests' 'pycryptodome>=3.18')
if ! "$pyenv/bin/python" -c 'import dronecan, pyulog, pymavlink, yaml, bokeh, scipy, pyfftw, simplekml, smopy, Crypto' >/dev/null 2>&1; then
  echo "test.sh: installing ${pydeps[*]} into $pyenv (python3 -m venv; pip install)"
  python3 -m venv "$pyenv" || {
    echo "test.sh: python3 -m venv failed; install python3-venv (Debian: sudo apt-get install -y python3-venv)" >&2
    exit 2
  }
  "$pyenv/bin/pip" install -q "${pydeps[@]}"
fi
export HIL_PYTHON="$PWD/$pyenv/bin/python"

# (Flight Review on the gateway's ULog needs the vcan suite's flight: it
# runs after the suite, below.)
gateway_ulog_test='test(flight_review_draws_the_fixed_wing_plots_from_the_gateway_over_vcan)'
cargo nextest run --workspace --no-fail-fast -E "not binary(vcan) and not $gateway_ulog_test" "$@"

# The vcan suite's two binaries were built by the nextest run above (same
# profile and features): `hil` for the gateway crate's integration tests,
# and tests/tests/vcan.rs. Listing them costs no rebuild.
# The real-time suite runs the test profile's optimised `hil` (opt-level 3,
# debug assertions on; Cargo.toml): its deadlines hold under emulation and
# host load only with an optimised control step. A plain `cargo build`
# (opt-level 0) writes the same path, target/debug/hil, and a fresh nextest
# build does not write it back: then it is rebuilt here.
hil_bin=target/debug/hil
if ! "$hil_bin" --version 2>/dev/null | grep -q 'opt-level 3'; then
  echo "test.sh: $hil_bin is not the optimised test-profile build ($("$hil_bin" --version 2>/dev/null || echo missing)): rebuilding it"
  touch gateway/src/main.rs
  cargo build --profile test -p gateway --bin hil
fi
echo "test.sh: the vcan suite flies $("$hil_bin" --version)"
test_bin=$(cargo nextest list --workspace --message-format json 2>/dev/null |
  python3 -c 'import json, sys
for name, suite in json.load(sys.stdin)["rust-suites"].items():
    if name == "tests::vcan":
        print(suite["binary-path"])')
[ -n "$test_bin" ] || { echo "could not build the vcan suite" >&2; exit 1; }
gateway_ulog=$PWD/target/vcan-guest/gateway-flight.ulg
if [ -e /sys/class/net/vcan0 ]; then
  echo "vcan0 exists: running the vcan suite natively"
  mkdir -p target/vcan-guest && rm -f target/vcan-native.export "$gateway_ulog"
  HIL_BIN="$hil_bin" VCAN_IFACE=vcan0 VCAN_EXPORT=$PWD/target/vcan-native.export "$test_bin" --test-threads=1 --show-output | tee target/vcan-native.log
  n=$(grep -c '^test vcan_.* \.\.\. ' target/vcan-native.log || true)
  echo "vcan suite: $n tests ran natively on vcan0"
  python3 -c 'import struct, sys; d = open(sys.argv[1], "rb"); n = struct.unpack("<Q", d.read(8))[0]; open(sys.argv[2], "wb").write(d.read(n))' \
    target/vcan-native.export "$gateway_ulog" 2>/dev/null || true
else
  echo "no vcan0 on this host: running the vcan suite inside a QEMU guest"
  scripts/vcan-guest.sh "$hil_bin" "$test_bin"
fi

# PX4 Flight Review's plotting on the real-time gateway's ULog of the vcan
# mission (exported by the suite; the test fails if there is none).
HIL_GATEWAY_ULOG="$gateway_ulog" cargo nextest run --workspace -E "$gateway_ulog_test"
