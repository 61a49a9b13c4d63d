#!/usr/bin/env bash
# Run a shell command inside the vcan VM (tests/vm/prepare.sh), in the current folder, with
# this machine's Python and files (read-only, writes go to a tmpfs) and a real vcan0.
# Usage: tests/vm/run.sh TIMEOUT_S 'command'. Exit status: the command's own.
set -euo pipefail
TIMEOUT="$1"; shift
CACHE=$(bash "$(dirname "$0")/prepare.sh")
OUT=$(mktemp -d /tmp/vcan-vm.XXXXXX)
pwd > "$OUT/cwd"
printf '%s\n' "$*" > "$OUT/cmd"
{ echo "export PATH='$PATH'"; echo "export HOME='$HOME'"; env | grep -E '^(FORMATION_|PYTHON|VIRTUAL_ENV|PYENV)' | sed "s/^\([^=]*\)=\(.*\)$/export \1='\2'/"; } > "$OUT/env"
ACCEL=tcg  # /dev/kvm here is a paravirtual nested module that hangs stock kernels (VCAN.md)
# VM_HOSTFWD=tcp:127.0.0.1:HOSTPORT-:GUESTPORT gives the VM a NIC on QEMU's user network
# (guest 10.0.2.15) with that port forwarded from the host; else no network at all
NIC="-nic none"
[ -n "${VM_HOSTFWD:-}" ] && NIC="-nic user,model=virtio-net-pci,hostfwd=$VM_HOSTFWD"
timeout "$TIMEOUT" qemu-system-x86_64 -M pc -accel "$ACCEL" -cpu max -smp 1 -m 2048 \
  -nodefaults -no-user-config -display none $NIC -monitor none -serial file:"$OUT/console" -no-reboot \
  -kernel "$CACHE/vmlinuz" -initrd "$CACHE/initramfs.gz" \
  -append "console=ttyS0 panic=-1 quiet" \
  -fsdev local,path=/,readonly=on,security_model=none,multidevs=remap,id=hostroot -device virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot \
  -fsdev local,path="$OUT",security_model=none,id=out -device virtio-9p-pci,fsdev=out,mount_tag=out \
  || { echo "qemu failed or timed out (rc $?)"; tail -20 "$OUT/console"; }
cat "$OUT/log" 2>/dev/null || true
if [ ! -f "$OUT/rc" ]; then echo "the VM did not run the command"; tail -30 "$OUT/console"; exit 99; fi
rc=$(cat "$OUT/rc")
rm -rf "$OUT"
exit "$rc"
