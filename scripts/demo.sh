#!/usr/bin/env bash
# The main job, with no hardware: paper B's cooperative-transport controller runs closed loop in
# `bridge run` (20 ms real-time loop, safety supervisor, MCAP capture) against the project's
# emulators of the Sawyer (UDP interface, 30 Hz joint-velocity lag) and of the ATI Net F/T
# (RDT over UDP, calibration over TCP/HTTP), all on 127.0.0.1 and over the real wire formats.
#
#   bash scripts/demo.sh [SECONDS]        (default 15; capture in target/demo/)
#
# The emulated sensor reads only noise here (no operator is scripted yet, issue 7), so the arm
# holds its home configuration while every layer runs; the run ends with a planned ramp-down,
# then `bridge inspect` summarises the capture and `bridge replay` checks it bit for bit.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-15}
out=target/demo
mkdir -p "$out"
cargo build --release -p bridge
bridge=target/release/bridge

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
"$bridge" emulate sawyer --bind 127.0.0.1:45000 & pids+=($!)
"$bridge" emulate netft --rdt-port 49152 --tcp-port 49151 --http-port 8080 \
  --noise-force 0.02 --noise-torque 0.001 & pids+=($!)
sleep 1

set +e
"$bridge" run --config configs/transport-sawyer-emulated.toml --seconds "$seconds" \
  --capture "$out/transport.mcap"
rc=$?
set -e
[ "$rc" -eq 0 ] || { echo "demo: bridge run exited with $rc (3 = safety stop)"; exit "$rc"; }
cleanup
echo "== bridge inspect $out/transport.mcap"
"$bridge" inspect "$out/transport.mcap"
echo "== bridge replay $out/transport.mcap (re-runs the controller on the recorded inputs)"
"$bridge" replay "$out/transport.mcap"
echo "demo: ok; capture: $out/transport.mcap"
