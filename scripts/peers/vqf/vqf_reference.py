#!/usr/bin/env python3
"""Runs the VQF authors' reference filter (PyPI vqf 2.1.2, class `VQF`: the C++ full VQF
with rest and motion bias estimation and magnetic disturbance rejection) over a recorded
gyro/acc/mag sequence, for drivers/tests/xsens_vqf_crosscheck.rs.

stdin: first line `ts tau_acc tau_mag`, then one line per sample:
    gx gy gz ax ay az            (no magnetometer sample)
    gx gy gz ax ay az mx my mz   (with magnetometer sample)
in rad/s, m/s^2 and arbitrary units. Each sample is fed as updateGyr, updateAcc and, when
present, updateMag (the order vqf-rs' update() and our OrientationTracker use).

stdout: one line per sample with 17 significant digits (exact float64 round trip):
    q6w q6x q6y q6z q9w q9x q9y q9z bx by bz rest magdist
"""
import sys

import numpy as np
from vqf import VQF


def main() -> int:
    header = sys.stdin.readline().split()
    ts, tau_acc, tau_mag = (float(v) for v in header)
    f = VQF(ts, tauAcc=tau_acc, tauMag=tau_mag)
    out = []
    for line in sys.stdin:
        v = [float(x) for x in line.split()]
        if len(v) not in (6, 9):
            print(f"bad sample line: {line!r}", file=sys.stderr)
            return 2
        f.updateGyr(np.array(v[0:3], dtype=float))
        f.updateAcc(np.array(v[3:6], dtype=float))
        if len(v) == 9:
            f.updateMag(np.array(v[6:9], dtype=float))
        q6 = f.getQuat6D()
        q9 = f.getQuat9D()
        bias, _sigma = f.getBiasEstimate()
        vals = list(q6) + list(q9) + list(bias)
        out.append(
            " ".join(f"{x:.17g}" for x in vals)
            + f" {int(f.getRestDetected())} {int(f.getMagDistDetected())}"
        )
    sys.stdout.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
