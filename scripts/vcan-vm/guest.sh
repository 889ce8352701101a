#!/bin/bash
# PID 1 on the overlay root (the host's own userland): bring up vcan interfaces, run the command
# written by run.sh, stream its output to ttyS1 and its exit code to ttyS2, power off.
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
mount -t tmpfs tmpfs /run
mkdir -p /dev/shm /dev/pts
mount -t tmpfs tmpfs /dev/shm
mount -t devpts -o ptmxmode=666 devpts /dev/pts
ip link set lo up
cmd=; ifaces=vcan0
for arg in $(cat /proc/cmdline); do
  case "$arg" in hrc.cmd=*) cmd=${arg#hrc.cmd=};; hrc.vcan=*) ifaces=${arg#hrc.vcan=};; esac
done
if [ "$ifaces" != none ]; then
  modprobe vcan && modprobe can-raw || echo "guest: loading vcan modules failed"
  for i in ${ifaces//,/ }; do ip link add dev "$i" type vcan && ip link set "$i" up; done
fi
stty -F /dev/ttyS1 raw -echo 2>/dev/null
if [ -n "$cmd" ]; then
  bash "$cmd" </dev/null 2>&1 | cat > /dev/ttyS1
  rc=${PIPESTATUS[0]}
else
  rc=125
fi
echo "$rc" > /dev/ttyS2
sync
poweroff -f >/dev/null 2>&1
