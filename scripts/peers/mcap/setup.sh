#!/usr/bin/env bash
# Creates the venv with the reference MCAP reader used by bridge/tests/capture_python.rs:
#   mcap 1.6.0 and mcap-protobuf-support 0.6.0 (Foxglove's Python packages), with their
#   dependencies pinned (protobuf 7.36.2, zstandard 0.25.0, lz4 4.4.5).
# The venv lives at <repo>/.venv-mcap (gitignored). Idempotent: re-running checks the pins.
# Usage: bash scripts/peers/mcap/setup.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV=.venv-mcap
PY=${PYTHON:-python3}
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
  "mcap==1.6.0" "mcap-protobuf-support==0.6.0" \
  "protobuf==7.36.2" "zstandard==0.25.0" "lz4==4.4.5"
"$VENV/bin/python" - <<'PY'
import importlib.metadata as m
for name, want in (("mcap", "1.6.0"), ("mcap-protobuf-support", "0.6.0"), ("protobuf", "7.36.2")):
    got = m.version(name)
    assert got == want, f"{name} {got} != {want}"
    print(f"{name} {got}")
import mcap_protobuf.decoder  # noqa: F401
PY
echo "ok: $VENV ready"
