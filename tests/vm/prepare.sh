#!/usr/bin/env bash
# Prepare a tiny VM with real SocketCAN (vcan0) for machines whose kernel lacks CAN
# (docs/vcan.md): QEMU from Debian, the stock Debian kernel and its CAN, virtio and 9p
# modules, a busybox initramfs. Cached in $FORMATION_VM_CACHE (default ~/.cache/formation-cosim/vcan-vm-2).
# Prints the cache folder. Idempotent: does nothing when the cache is complete.
set -euo pipefail
# the folder names the VM's version: 2 adds virtio-net and /dev/shm (two-machine tests of the CAN gateway)
CACHE="${FORMATION_VM_CACHE:-$HOME/.cache/formation-cosim/vcan-vm-2}"
mkdir -p "$CACHE"
if [ -f "$CACHE/ready" ] && command -v qemu-system-x86_64 >/dev/null; then echo "$CACHE"; exit 0; fi

export DEBIAN_FRONTEND=noninteractive
if ! command -v qemu-system-x86_64 >/dev/null; then
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends qemu-system-x86 >/dev/null
fi
[ -n "$(ls /var/lib/apt/lists/*Packages 2>/dev/null | head -1)" ] || apt-get update -qq >/dev/null

DL="$CACHE/dl"
rm -rf "$DL" && mkdir -p "$DL" && chmod 777 "$DL"
# the kernel's ABI name changes with security updates: resolve it through the metapackage
KPKG=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
[ -n "$KPKG" ] || { echo "cannot resolve the kernel package of linux-image-amd64" >&2; exit 1; }
(cd "$DL" && apt-get download -qq "$KPKG" busybox-static >/dev/null)
rm -rf "$CACHE/root" && mkdir -p "$CACHE/root"
for deb in "$DL"/*.deb; do dpkg-deb -x "$deb" "$CACHE/root"; done
KVER=${KPKG#linux-image-}
MODDIR="$CACHE/root/lib/modules/$KVER"
cp "$CACHE/root/boot/vmlinuz-$KVER" "$CACHE/vmlinuz"

# initramfs: static busybox, the modules in load order, /init
IR="$CACHE/initramfs"
rm -rf "$IR" && mkdir -p "$IR"/{bin,dev,proc,sys,mnt/host,mnt/out,mnt/rw,mnt/root,modules}
cp "$CACHE/root/bin/busybox" "$IR/bin/busybox"
for m in virtio virtio_ring virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci netfs fscache 9pnet \
         9pnet_virtio 9p overlay can can-dev can-raw vcan failover net_failover virtio_net; do
  src=$(find "$MODDIR/kernel" -name "$m.ko*" | head -1)
  if [ -z "$src" ]; then
    grep -qE "/${m}\.ko" "$MODDIR/modules.builtin" 2>/dev/null && continue
    echo "module $m: neither a module nor built in" >&2; exit 1
  fi
  case "$src" in
    *.xz) xz -dc "$src" > "$IR/modules/$m.ko" ;;
    *.zst) zstd -qdc "$src" > "$IR/modules/$m.ko" ;;
    *) cp "$src" "$IR/modules/$m.ko" ;;
  esac
  echo "$m" >> "$IR/modules/order"
done
cat > "$IR/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
# load order by retries: a module whose dependencies are not loaded yet fails, then succeeds
for pass in 1 2 3 4; do for m in $(cat /modules/order); do insmod /modules/$m.ko 2>/dev/null; done; done
mount -t 9p -o trans=virtio,version=9p2000.L,ro hostroot /mnt/host
mount -t 9p -o trans=virtio,version=9p2000.L out /mnt/out
mount -t tmpfs tmpfs /mnt/rw; mkdir -p /mnt/rw/upper /mnt/rw/work
mount -t overlay overlay -o lowerdir=/mnt/host,upperdir=/mnt/rw/upper,workdir=/mnt/rw/work /mnt/root
mount --move /proc /mnt/root/proc; mount --move /sys /mnt/root/sys; mount --move /dev /mnt/root/dev
mkdir -p /mnt/root/mnt/out && mount --move /mnt/out /mnt/root/mnt/out
mkdir -p /mnt/root/dev/shm && mount -t tmpfs shm /mnt/root/dev/shm  # POSIX shared memory (Zenoh uses it)
ip link add dev vcan0 type vcan && ip link set up vcan0
ip link set lo up
# with a NIC (tests/vm/run.sh, VM_HOSTFWD): QEMU's user network, the host at 10.0.2.2
if ip link show eth0 >/dev/null 2>&1; then
  ip link set eth0 up && ip addr add 10.0.2.15/24 dev eth0 && ip route add default via 10.0.2.2
fi
chroot /mnt/root /bin/sh -c 'cd "$(cat /mnt/out/cwd)" && . /mnt/out/env && sh /mnt/out/cmd > /mnt/out/log 2>&1; echo $? > /mnt/out/rc'
sync
poweroff -f
INIT
chmod +x "$IR/init"
(cd "$IR" && find . | "$CACHE/root/bin/busybox" cpio -o -H newc 2>/dev/null | gzip -1 > "$CACHE/initramfs.gz")
rm -rf "$DL" "$CACHE/root" "$IR"
touch "$CACHE/ready"
echo "$CACHE"
