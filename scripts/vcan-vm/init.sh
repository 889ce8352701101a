#!/bin/busybox sh
# PID 1 of the initramfs: mount the host's / read-only over 9p under a tmpfs overlay, mount the
# kernel's module tree, then switch_root into the host's userland and run guest.sh.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in virtio_ring virtio virtio_pci_legacy_dev virtio_pci_modern_dev virtio_pci netfs fscache \
         9pnet 9pnet_virtio 9p overlay; do
  [ -e /modules/$m.ko ] && insmod /modules/$m.ko
done
opts_ro="trans=virtio,version=9p2000.L,msize=512000,cache=loose,ro"
if ! mount -t 9p -o "$opts_ro" host /lower; then echo "init: cannot mount host /"; poweroff -f; fi
mount -t tmpfs -o size=75% tmpfs /upper
mkdir -p /upper/data /upper/work
if ! mount -t overlay overlay -o lowerdir=/lower,upperdir=/upper/data,workdir=/upper/work /root; then
  echo "init: overlay failed"; poweroff -f
fi
kver=$(uname -r)
mkdir -p /root/lib/modules/$kver
mount -t 9p -o "$opts_ro" modules /root/lib/modules/$kver
for arg in $(cat /proc/cmdline); do
  case "$arg" in
    hrc.share*=*) tag=${arg%%=*}; tag=${tag#hrc.}; path=${arg#*=}
      mkdir -p /root$path
      mount -t 9p -o "trans=virtio,version=9p2000.L,msize=512000,cache=mmap" "$tag" /root$path ;;
  esac
done
cp /guest.sh /root/.hrc-guest.sh
for d in proc sys dev; do mount --move /$d /root/$d; done
exec switch_root /root /.hrc-guest.sh
