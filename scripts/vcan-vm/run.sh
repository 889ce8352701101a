#!/usr/bin/env bash
# Runs one command inside a throw-away qemu VM (software emulation) that has real SocketCAN:
#   run.sh [--vcan vcan0[,vcan1]|none] [--share DIR]... [--timeout SECONDS] -- COMMAND [ARGS...]
# HRC_VM_SHARE=DIR[:DIR...] adds --share DIRs (for cargo's runner, which takes no flags).
# The guest sees the host's / read-only (writes go to a tmpfs overlay and vanish, except inside
# --share DIRs), the current directory and environment, and vcan0 up. The command's output is
# printed here; run.sh exits with the command's exit code, or 124 if the VM gave none.
# Usable as a cargo runner: --config 'target.x86_64-unknown-linux-gnu.runner=["scripts/vcan-vm/run.sh","--"]'
set -euo pipefail
cache=${HRC_VM_CACHE:-$HOME/.cache/hrc-vcan-vm}
timeout_s=${HRC_VM_TIMEOUT:-900}
vcan=vcan0
shares=()
while [ $# -gt 0 ]; do
  case "$1" in
    --vcan) vcan=$2; shift 2 ;;
    --share) shares+=("$(realpath "$2")"); shift 2 ;;
    --timeout) timeout_s=$2; shift 2 ;;
    --) shift; break ;;
    *) break ;;
  esac
done
if [ -n "${HRC_VM_SHARE:-}" ]; then
  IFS=: read -r -a extra <<< "$HRC_VM_SHARE"
  for dir in "${extra[@]}"; do [ -n "$dir" ] && shares+=("$(realpath "$dir")"); done
fi
[ $# -gt 0 ] || { sed -n '2,9p' "$0" >&2; exit 2; }
[ -f "$cache/kernel-version" ] || { echo "run.sh: no prepared kernel in $cache; run scripts/vcan-vm/prepare.sh" >&2; exit 2; }
kver=$(cat "$cache/kernel-version")
work=$(mktemp -d "${TMPDIR:-/tmp}/hrc-vm.XXXXXX")
trap 'rm -rf "$work"' EXIT

# The command script the guest runs: same environment, same directory.
{
  while IFS= read -r -d '' entry; do
    name=${entry%%=*}
    case "$name" in PWD|OLDPWD|SHLVL|_|HOSTNAME|BASH_FUNC_*|*[!A-Za-z0-9_]*) continue ;; esac
    printf 'export %s=%q\n' "$name" "${entry#*=}"
  done < <(env -0)
  printf 'cd %q || exit 126\n' "$PWD"
  printf 'exec'; printf ' %q' "$@"; printf '\n'
} > "$work/cmd.sh"
: > "$work/rc"

append="console=ttyS0 loglevel=4 panic=-1 mitigations=off hrc.cmd=$work/cmd.sh hrc.vcan=$vcan"
fs=(-fsdev "local,id=host,path=/,security_model=none,readonly=on,multidevs=remap"
    -device virtio-9p-pci,fsdev=host,mount_tag=host
    -fsdev "local,id=modules,path=$cache/kernel/lib/modules/$kver,security_model=none,readonly=on"
    -device virtio-9p-pci,fsdev=modules,mount_tag=modules)
n=0
for dir in "${shares[@]}"; do
  fs+=(-fsdev "local,id=share$n,path=$dir,security_model=none,multidevs=remap"
       -device "virtio-9p-pci,fsdev=share$n,mount_tag=share$n")
  append+=" hrc.share$n=$dir"
  n=$((n + 1))
done

# KVM on this kind of machine hangs on a stock kernel: software emulation (TCG) is the default.
set +e
timeout -k 5 "$timeout_s" qemu-system-x86_64 -accel "${HRC_VM_ACCEL:-tcg,thread=multi}" -cpu max \
  -m "${HRC_VM_MEM:-1G}" -smp "${HRC_VM_SMP:-2}" \
  -kernel "$cache/vmlinux-$kver" -initrd "$cache/initramfs.img" -append "$append" \
  -display none -monitor none -nodefaults -no-reboot -nic none \
  -serial file:"$work/console.log" -serial stdio -serial file:"$work/rc" "${fs[@]}" </dev/null
qemu_rc=$?
set -e
rc=$(tr -dc '0-9' < "$work/rc")
if [ -z "$rc" ]; then
  echo "run.sh: the VM returned no exit code (qemu/timeout status $qemu_rc); kernel console tail:" >&2
  tail -n 30 "$work/console.log" >&2
  exit 124
fi
exit "$rc"
