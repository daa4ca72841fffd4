#!/usr/bin/env bash
# Creates virtual CAN interfaces and brings them up (idempotent).
#   sudo ./vcan-setup.sh              # vcan0
#   sudo ./vcan-setup.sh vcan0 vcan1  # several
# On a kernel without SocketCAN it says so and points to the QEMU route.
set -euo pipefail
ifaces=("$@")
[ ${#ifaces[@]} -gt 0 ] || ifaces=(vcan0)

no_can() {
  cat >&2 <<MSG
error: this kernel has no SocketCAN ($1).
  vcan needs CONFIG_CAN, CONFIG_CAN_RAW and CONFIG_CAN_VCAN (modules can, can-raw, vcan).
  On such a host the test suite runs the vcan tests inside a QEMU guest booted from
  Debian's kernel package instead: ./test.sh does that automatically (see README,
  "The vcan suite"), or run scripts/vcan-guest.sh directly.
MSG
  exit 1
}

if [ "$(id -u)" -ne 0 ]; then
  echo "error: creating network interfaces needs root: sudo $0 ${ifaces[*]}" >&2
  exit 1
fi
for m in can can_raw vcan; do
  if ! grep -qw "^$m" /proc/modules 2>/dev/null; then
    modprobe "$m" 2>/dev/null || true
  fi
done
if [ ! -d /sys/module/can ] && ! grep -q '\bcan\b' /proc/net/protocols 2>/dev/null; then
  [ -d /proc/sys/net/can ] || no_can "module 'can' is not available"
fi
for i in "${ifaces[@]}"; do
  if ip link show "$i" >/dev/null 2>&1; then
    echo "$i exists"
  else
    ip link add dev "$i" type vcan 2>/dev/null || no_can "'ip link add dev $i type vcan' failed"
    echo "$i created"
  fi
  ip link set dev "$i" txqlen 1000 2>/dev/null || true
  ip link set dev "$i" up
  echo "$i up"
done
