#!/usr/bin/env bash
# Creates the venv with python-can, the independent SocketCAN peer of the Net F/T CAN emulator
# (drivers/tests/netft_can.rs, run inside the VM). Lives at <repo>/.venv-can (gitignored).
# Usage: bash scripts/peers/can/setup.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV=.venv-can
if [ ! -x "$VENV/bin/python" ]; then
  "${PYTHON:-python3}" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "python-can==4.6.1"
"$VENV/bin/python" -c 'import can, sys; assert can.__version__ == "4.6.1", can.__version__; print("python-can", can.__version__)'
