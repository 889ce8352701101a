#!/usr/bin/env bash
# Creates the venv with the real Net F/T clients used by drivers/tests/netft_interop.rs:
#   NetFT 2.0.1 (CameronDevine, CLI `NetFT`) and pynetft 2.1.3 (netft-cpp core).
# The venv lives at <repo>/.venv-netft (gitignored). Idempotent: re-running checks the pins.
# Usage: bash scripts/peers/netft/setup.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV=.venv-netft
PY=${PYTHON:-python3}
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
  "NetFT==2.0.1" "pynetft==2.1.3"
"$VENV/bin/python" - <<'PY'
import importlib.metadata as m
for name, want in (("NetFT", "2.0.1"), ("pynetft", "2.1.3")):
    got = m.version(name)
    assert got == want, f"{name} {got} != {want}"
    print(f"{name} {got}")
PY
test -x "$VENV/bin/NetFT" || { echo "NetFT CLI missing in $VENV/bin" >&2; exit 1; }
echo "ok: $VENV ready"
