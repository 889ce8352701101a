#!/usr/bin/env bash
# Creates the venv with the real Franka peers used by drivers/tests/franka_interop.rs:
#   <repo>/.venv-franka/ with pylibfranka==0.21.3 (libfranka 0.21.3, FCI v10 client).
# panda-python==1.1.1 (libfranka 0.9.2, FCI v5) and franka-rs==0.4.0 (pure-Rust client, Python
# wheel; v10 with a v5 fallback) are installed too unless FRANKA_PEERS_MINIMAL=1.
# Idempotent: re-running only installs what is missing. Usage: bash scripts/peers/franka/setup.sh
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
VENV="$ROOT/.venv-franka"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    "pylibfranka==0.21.3" "numpy>=2"
if [ "${FRANKA_PEERS_MINIMAL:-0}" != "1" ]; then
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "panda-python==1.1.1" \
        || echo "setup.sh: panda-python==1.1.1 could not be installed (v5 interop will be skipped)" >&2
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "franka-rs==0.4.0" \
        || echo "setup.sh: franka-rs==0.4.0 could not be installed (its interop test will fail)" >&2
fi
"$VENV/bin/python" -c "import pylibfranka; print('pylibfranka ok')"
