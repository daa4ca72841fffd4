#!/usr/bin/env bash
# Runs the vcan test suite inside a QEMU guest booted from Debian's own
# kernel package, for hosts whose kernel has no SocketCAN.
#   scripts/vcan-guest.sh HIL_BIN VCAN_TEST_BIN
# Needs qemu-system-x86_64, cpio, busybox (static), iproute2 and apt-get
# download access to Debian's archive (for the kernel package). Prints the
# guest's test output and a summary line; exits with the suite's status.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
hil_bin=$(readlink -f "$1")
test_bin=$(readlink -f "$2")
work=${VCAN_GUEST_DIR:-$root/target/vcan-guest}
mkdir -p "$work"
cd "$work"

for t in qemu-system-x86_64 cpio busybox ldd; do
  command -v "$t" >/dev/null || { echo "vcan-guest: $t is missing (apt-get install qemu-system-x86 cpio busybox-static)" >&2; exit 2; }
done

# 1. The kernel: exactly the package linux-image-amd64 depends on.
pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
[ -n "$pkg" ] || { echo "vcan-guest: cannot resolve linux-image-amd64 (run apt-get update)" >&2; exit 2; }
if [ ! -d "kernel-$pkg" ]; then
  ls "${pkg}"_*.deb >/dev/null 2>&1 || apt-get download "$pkg" 2>&1 | grep -v '^W: Download is performed unsandboxed' || true
  deb=$(ls "${pkg}"_*.deb | head -n1)
  rm -rf "kernel-$pkg.tmp" && dpkg -x "$deb" "kernel-$pkg.tmp" && mv "kernel-$pkg.tmp" "kernel-$pkg"
fi
vmlinuz=$(ls "kernel-$pkg"/boot/vmlinuz-* | head -n1)
moddir=$(ls -d "kernel-$pkg"/lib/modules/* | head -n1)

# 2. The initramfs: busybox, the CAN modules, iproute2's ip, the binaries and their libraries.
rm -rf initramfs && mkdir -p initramfs/{bin,sbin,proc,sys,dev,tmp,modules,etc}
cp "$(command -v busybox)" initramfs/bin/busybox
for a in sh mount mkdir cat echo sleep insmod ls dmesg grep seq tr; do ln -sf busybox "initramfs/bin/$a"; done
copy_with_libs() { # SRC DEST
  cp "$1" "initramfs$2"
  ldd "$1" 2>/dev/null | awk '{for (i = 1; i <= NF; i++) if ($i ~ /^\//) print $i}' | while read -r lib; do
    mkdir -p "initramfs$(dirname "$lib")"
    cp -L "$lib" "initramfs$lib"
  done
}
copy_with_libs "$(command -v ip)" /sbin/ip
copy_with_libs "$hil_bin" /bin/hil
copy_with_libs "$test_bin" /bin/vcan-tests
# the airframe profiles the suite flies, with the files they name
mkdir -p initramfs/repo/dbc
cp -r "$root/profiles" "$root/missions" initramfs/repo/
cp "$root/dbc/hil.dbc" "$root/dbc/busmap.toml" initramfs/repo/dbc/
# pydronecan, for the interop test's servo node (HIL_PYTHON: test.sh's
# virtual environment): the interpreter and its libraries at their host
# paths, the standard-library modules the servo imports, and the dronecan
# package under /pylib
if [ -n "${HIL_PYTHON:-}" ] && "$HIL_PYTHON" -c 'import dronecan' 2>/dev/null; then
  py=$(readlink -f "$HIL_PYTHON")
  site=$("$HIL_PYTHON" -c 'import dronecan, os; print(os.path.dirname(os.path.dirname(dronecan.__file__)))')
  mkdir -p "initramfs$(dirname "$py")"
  copy_with_libs "$py" "$py"
  "$py" "$root/scripts/guest-python-modules.py" "$site" | while read -r f; do
    mkdir -p "initramfs$(dirname "$f")"
    cp -r "$f" "initramfs$f"
    case "$f" in *.so) copy_with_libs "$f" "$f" ;; esac
  done
  mkdir -p initramfs/pylib initramfs/repo/tests/interop
  cp -r "$site/dronecan" initramfs/pylib/
  cp "$root/tests/interop/dronecan_servo.py" initramfs/repo/tests/interop/
  printf '%s' "$py" > initramfs/python
fi
# debug info only bloats the initramfs
if command -v strip >/dev/null; then strip --strip-debug initramfs/bin/hil initramfs/bin/vcan-tests; fi
# the CAN modules, and virtio's block driver for the export disk
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko \
  drivers/virtio/virtio.ko drivers/virtio/virtio_ring.ko drivers/virtio/virtio_pci_modern_dev.ko \
  drivers/virtio/virtio_pci_legacy_dev.ko drivers/virtio/virtio_pci.ko drivers/block/virtio_blk.ko; do
  src="$moddir/kernel/$m"
  if [ -f "$src" ]; then cp "$src" initramfs/modules/
  elif [ -f "$src.xz" ]; then xz -dc "$src.xz" > "initramfs/modules/$(basename "$m")"
  else echo "vcan-guest: module $m not found in $pkg" >&2; exit 2; fi
done
cat > initramfs/init <<'INIT'
#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mount -t tmpfs tmp /tmp
for m in can can-raw can-dev vcan; do insmod /modules/$m.ko || echo "VCAN-GUEST: insmod $m failed"; done
# virtio's modules in two passes (a module whose dependency is not yet in
# fails the first time)
for pass in 1 2; do
  for m in virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci virtio_blk; do
    grep -q "^$m " /proc/modules || insmod /modules/$m.ko 2>/tmp/insmod.err || [ $pass = 1 ] || echo "VCAN-GUEST: insmod $m: $(cat /tmp/insmod.err)"
  done
done
# the export disk: the suite writes files the host checks after the boot
for _ in $(seq 1 50); do [ -b /dev/vda ] && break; sleep 0.1; done
if [ -b /dev/vda ]; then export VCAN_EXPORT=/dev/vda; else echo "VCAN-GUEST: no export disk ($(ls /sys/block | tr '\n' ' '))"; fi
ip link set up lo
ip link add dev vcan0 type vcan
ip link set dev vcan0 up
echo "VCAN-GUEST: kernel $(cat /proc/version | cut -d' ' -f3), vcan0 $(cat /sys/class/net/vcan0/operstate 2>/dev/null)"
if [ -f /python ]; then export HIL_PYTHON="$(cat /python)" PYTHONPATH=/pylib; fi
HIL_BIN=/bin/hil HIL_REPO=/repo VCAN_IFACE=vcan0 VCAN_GUEST=1 RUST_BACKTRACE=0 /bin/vcan-tests --test-threads=1 --show-output $(cat /filter)
echo "VCAN-GUEST-EXIT: $?"
echo o > /proc/sysrq-trigger
sleep 5
INIT
chmod +x initramfs/init
# VCAN_FILTER: run only the vcan tests whose names contain it (libtest filter)
printf '%s' "${VCAN_FILTER:-}" > initramfs/filter
(cd initramfs && find . | cpio -o -H newc --quiet | gzip -1) > initrd.gz
# The export disk: a test writes a file to it as an 8-byte little-endian
# length and the bytes (the gateway's flight.ulg, for Flight Review).
rm -f export.img gateway-flight.ulg && truncate -s 256M export.img

# 3. Boot (TCG: KVM hangs in the firmware on these hosts). Inside the guest
# the gateway and the plant run SCHED_FIFO, but the guest itself is one
# host process: under host load it gets its fair share of the CPUs and
# its clock runs on, so its deadlines slip. As root the guest runs at
# nice VCAN_GUEST_NICE (-15: about 97 % of the CPU against one busy
# process at nice 0), the host-side counterpart of the real-time priority
# the processes have natively; 0 turns it off.
nice_level=${VCAN_GUEST_NICE:--15}
prio=()
if [ "$nice_level" != 0 ] && [ "$(id -u)" = 0 ]; then prio=(nice -n "$nice_level"); fi
echo "vcan-guest: booting $pkg under QEMU (TCG) with $(du -h initrd.gz | cut -f1) of initramfs${prio:+, at nice $nice_level}"
"${prio[@]}" timeout "${VCAN_GUEST_TIMEOUT:-1500}" qemu-system-x86_64 -accel tcg -m 2048 -smp 2 -nographic -no-reboot \
  -drive file=export.img,format=raw,if=virtio \
  -kernel "$vmlinuz" -initrd initrd.gz -append "console=ttyS0 quiet panic=-1" < /dev/null | tee console.log | grep -v '^\s*$' || true
status=$(grep -a 'VCAN-GUEST-EXIT:' console.log | tail -n1 | awk '{print $2}' | tr -d '\r')
summary=$(grep -a '^test result:' console.log | tail -n1 | tr -d '\r')
python3 - "$work/export.img" "$work/gateway-flight.ulg" <<'PY' || true
import struct, sys
with open(sys.argv[1], "rb") as d:
    n = struct.unpack("<Q", d.read(8))[0]
    if 0 < n < 255 << 20:
        with open(sys.argv[2], "wb") as o:
            o.write(d.read(n))
        print("vcan-guest: the gateway's ULog (%d bytes) is in %s" % (n, sys.argv[2]))
PY
ran=$(grep -ac '^test vcan_.* \.\.\. ' console.log || true)
echo "vcan suite: $ran tests ran inside a QEMU guest (kernel $pkg): ${summary:-no result}"
[ "${status:-1}" = "0" ]
