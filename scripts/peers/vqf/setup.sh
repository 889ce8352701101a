#!/usr/bin/env bash
# Creates the venv with the VQF authors' reference implementation used by
# drivers/tests/xsens_vqf_crosscheck.rs: PyPI vqf 2.1.2 (C++ core, Python bindings) and numpy.
# The venv lives at <repo>/.venv-vqf (gitignored). Idempotent: re-running checks the pins.
# Usage: bash scripts/peers/vqf/setup.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV=.venv-vqf
PY=${PYTHON:-python3}
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
  "numpy==2.2.6" "vqf==2.1.2"
"$VENV/bin/python" - <<'PY'
import importlib.metadata as m
for name, want in (("vqf", "2.1.2"), ("numpy", "2.2.6")):
    got = m.version(name)
    assert got == want, f"{name} {got} != {want}"
    print(f"{name} {got}")
from vqf import VQF, BasicVQF, offlineVQF  # noqa: F401  (the classes the cross-check uses)
PY
echo "ok: $VENV ready"
