#!/usr/bin/env bash
# Prepares what run.sh boots: Debian's generic kernel (it has vcan, can-raw, 9p and overlay as
# modules), its module tree, and a small busybox initramfs. Idempotent; the result is cached.
#   prepare.sh [CACHE_DIR]        default: $HRC_VM_CACHE or ~/.cache/hrc-vcan-vm
# Host packages (installed by scripts/setup-vm.sh): qemu-system-x86 busybox-static kmod cpio.
set -euo pipefail
cache=${1:-${HRC_VM_CACHE:-$HOME/.cache/hrc-vcan-vm}}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$cache"
cd "$cache"

# The generic kernel package (the "cloud" flavour has no CONFIG_CAN and no 9p).
pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
[ -n "$pkg" ] || { echo "prepare: cannot resolve linux-image-amd64 (run apt-get update)" >&2; exit 1; }
kver=${pkg#linux-image-}
if [ ! -e "kernel/boot/vmlinuz-$kver" ]; then
  rm -rf kernel download && mkdir -p kernel download
  (cd download && apt-get download "$pkg" >/dev/null 2>&1)
  # Unpacked, never installed on the host.
  dpkg-deb -x download/"$pkg"_*.deb kernel
  depmod -b "$cache/kernel" "$kver"
  rm -rf download
fi
printf '%s\n' "$kver" > kernel-version

# qemu boots an uncompressed ELF vmlinux through its PVH entry point, seconds faster under TCG.
if [ ! -e "vmlinux-$kver" ]; then
  python3 - "kernel/boot/vmlinuz-$kver" "vmlinux-$kver" <<'PY'
import lzma, sys
blob = open(sys.argv[1], "rb").read()
start = blob.find(b"\xfd7zXZ\x00")
if start < 0:
    sys.exit("prepare: no xz payload in the kernel image")
open(sys.argv[2], "wb").write(lzma.LZMADecompressor().decompress(blob[start:]))
PY
fi

# initramfs: busybox and just the modules needed to mount the host's / over 9p under an overlay.
mods=kernel/lib/modules/$kver/kernel
rm -rf initramfs && mkdir -p initramfs/{bin,proc,sys,dev,modules,lower,upper,root}
cp /bin/busybox initramfs/bin/busybox
for m in drivers/virtio/virtio_ring drivers/virtio/virtio drivers/virtio/virtio_pci_legacy_dev \
         drivers/virtio/virtio_pci_modern_dev drivers/virtio/virtio_pci fs/netfs/netfs \
         fs/fscache/fscache net/9p/9pnet net/9p/9pnet_virtio fs/9p/9p fs/overlayfs/overlay; do
  if [ -e "$mods/$m.ko" ]; then cp "$mods/$m.ko" initramfs/modules/; fi
done
install -m 0755 "$here/init.sh" initramfs/init
install -m 0755 "$here/guest.sh" initramfs/guest.sh
(cd initramfs && find . | cpio -o -H newc --quiet | gzip -1) > initramfs.img
echo "prepare: kernel $kver ready in $cache"
