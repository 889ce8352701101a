#!/usr/bin/env bash
# The main job, with no hardware: paper B's cooperative-transport experiment (§8.3) closed loop.
# `bridge demo transport` starts, in one process, the emulated world (Sawyer with its 30 Hz
# joint-velocity lag, a guiding hand coupled to the tool by a spring that walks a 120 s path,
# the F/T signal chain with noise and the 73 Hz low-pass), the Sawyer emulator (UDP interface)
# and the ATI Net F/T emulator (RDT over UDP, calibration over TCP/HTTP) on 127.0.0.1, and
# `bridge run` (20 ms real-time loop, safety supervisor, MCAP capture) against them over the real
# wire formats. It prints the paper's outcomes next to the measured ones and exits 0 only if the
# run met them and draws the paper's figures from the capture (`bridge plot`, into
# target/demo/figures/); then `bridge inspect` summarises the capture and `bridge replay` checks
# it bit for bit.
#
#   bash scripts/demo.sh [EXPERIMENT] [SECONDS]    (default 1 and 120; capture in target/demo/)
set -euo pipefail
cd "$(dirname "$0")/.."
experiment=${1:-1}
seconds=${2:-120}
out=target/demo
mkdir -p "$out"
cargo build --release -p bridge
bridge=target/release/bridge

set +e
# Input budgets of 250 ms for a shared machine (README); an RT robot PC keeps the shipped ones.
"$bridge" demo transport --experiment "$experiment" --seconds "$seconds" --out "$out" \
  --input-budget-ms "${HRC_DEMO_INPUT_BUDGET_MS:-250}"
rc=$?
set -e
capture="$out/transport-exp$experiment.mcap"
[ -f "$capture" ] || { echo "demo: no capture written (exit $rc)"; exit "$rc"; }
echo "== bridge inspect $capture"
"$bridge" inspect "$capture"
echo "== bridge replay $capture (re-runs the controller on the recorded inputs)"
"$bridge" replay "$capture"
[ "$rc" -eq 0 ] || { echo "demo: the run missed an outcome (exit $rc)"; exit "$rc"; }
echo "demo: ok; capture: $capture, world truth: $out/transport-exp$experiment-world.csv, figures (paper B figs. 9–14): $out/figures/"
