#!/usr/bin/env bash
# Installs what the vcan VM needs (Debian packages) and prepares the cached kernel + initramfs.
# Safe to run repeatedly; a second run takes about a second.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
[ -x /bin/busybox ] || need+=(busybox-static)
command -v depmod >/dev/null || need+=(kmod)
command -v cpio >/dev/null || need+=(cpio)
command -v cansend >/dev/null || need+=(can-utils)
if [ ${#need[@]} -gt 0 ] || ! apt-cache depends linux-image-amd64 >/dev/null 2>&1; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  [ ${#need[@]} -eq 0 ] || apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
"$here/vcan-vm/prepare.sh"
