#!/usr/bin/env bash
# The project's whole test pass (what CI runs): formatting, lints, every test of every crate,
# the interop tests against real third-party peers (installed into venvs by their own scripts),
# and the SocketCAN tests inside a qemu VM (this kernel has no SocketCAN).
#
#   bash scripts/test.sh
#
# Needs root on a fresh machine (apt-get for the VM packages, network namespaces for the peers).
# HRC_SKIP_INTEROP=1 skips the third-party peers and HRC_SKIP_VM=1 the VM tests; each says so
# loudly and is reported as skipped, never as passed.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
mkdir -p target
rm -f target/test-output.txt target/test-output-vcan.txt target/reruns.log target/skips.log
summary=()
# Real-wire tests rerun, loudly, only on a proven host stall; each rerun is appended here and
# listed at the end, and more than MAX_RERUNS fail the pass (paper-level outcomes are asserted
# in virtual time, where no rerun exists).
export HRC_RERUN_LOG="$root/target/reruns.log"
# Tests that return early on purpose (HRC_SKIP_INTEROP=1 and a missing peer) append here: the
# closing line counts them as skipped, not passed.
export HRC_SKIP_LOG="$root/target/skips.log"
MAX_RERUNS=3

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (all targets, -D warnings)"
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo clippy -p drivers --features vcan-tests --tests --quiet -- -D warnings
cargo clippy -p bridge --features vcan-tests --tests --quiet -- -D warnings

if [ "${HRC_SKIP_INTEROP:-0}" != 1 ]; then
  echo "== third-party peers (PyPI venvs)"
  bash scripts/peers/franka/setup.sh
  bash scripts/peers/franka-sim/setup.sh
  bash scripts/peers/netft/setup.sh
  bash scripts/peers/can/setup.sh
  bash scripts/peers/vqf/setup.sh
  bash scripts/peers/mcap/setup.sh
  bash scripts/peers/ros1/setup.sh   # Debian rosmaster/rospy/rostopic/genpy (apt-get)
else
  echo "!! HRC_SKIP_INTEROP=1: third-party peer tests are SKIPPED"
  summary+=("interop: skipped (HRC_SKIP_INTEROP=1)")
fi

echo "== cargo test (workspace)"
cargo test --workspace --no-fail-fast 2>&1 | tee target/test-output.txt

if [ "${HRC_SKIP_VM:-0}" != 1 ]; then
  echo "== SocketCAN tests inside the VM (vcan0): the CAN driver and emulator, and paper B's"
  echo "   experiment 1 with the Net F/T on CAN (one VM boot per test binary)"
  bash scripts/setup-vm.sh
  # The scenario's captures are kept in target/vm-out (shared into the VM); its figures are
  # printed (--show-output).
  rm -rf target/vm-out && mkdir -p target/vm-out
  HRC_CAN_PYTHON="$root/.venv-can/bin/python" \
    HRC_VM_SHARE="$root/target/vm-out" HRC_SCENARIO_OUT="$root/target/vm-out" \
    cargo test -p drivers -p bridge --features drivers/vcan-tests,bridge/vcan-tests \
    --test netft_can --test scenario_transport_can \
    --config "target.x86_64-unknown-linux-gnu.runner=[\"$root/scripts/vcan-vm/run.sh\",\"--\"]" \
    -- --show-output 2>&1 | tee target/test-output-vcan.txt
else
  echo "!! HRC_SKIP_VM=1: SocketCAN tests are SKIPPED"
  summary+=("vcan: skipped (HRC_SKIP_VM=1)")
fi

for line in "${summary[@]}"; do echo "!! $line"; done
reruns=0
if [ -f target/reruns.log ]; then
  reruns=$(wc -l < target/reruns.log)
  echo "== real-wire reruns on a host stall: $reruns (at most $MAX_RERUNS)"
  sed 's/^/   rerun: /' target/reruns.log
fi
if [ "$reruns" -gt "$MAX_RERUNS" ]; then
  echo "!! $reruns reruns on host stalls, more than $MAX_RERUNS: this host is not fit to judge the real-wire tests"
  exit 1
fi
skips=0
if [ -f target/skips.log ]; then
  skips=$(wc -l < target/skips.log)
  echo "== tests skipped at run time: $skips"
  sed 's/^/   skipped: /' target/skips.log
fi
# One closing line over every cargo test run above (workspace and VM); a test that returned
# early on purpose is counted skipped, not passed.
cat target/test-output.txt target/test-output-vcan.txt 2>/dev/null \
  | awk -v s="$skips" '/^test result:/ {p += $4; f += $6; i += $8} END {printf "== all tests passed\n%d passed, %d failed, %d skipped\n", p - s, f, i + s}'
