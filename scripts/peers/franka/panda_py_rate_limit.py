#!/usr/bin/env python3
"""libfranka 0.9.2's own torque rate limiter (panda-python 1.1.1, raw `panda_py.libfranka.Robot`,
FCI v5) against a robot at HOST.

`Robot.control(callback, limit_rate=ON|OFF, cutoff_frequency=1000)` (1000 Hz turns libfranka's
low-pass filter off, so only the rate limiter shapes the torques): CYCLES torque callbacks that
return 0 Nm, then a STEP_NM step on joint 1 from cycle STEP_AT for HOLD cycles, then 0 Nm again,
then motion_finished. The robot records what it receives. Prints one JSON object; exit 0 when
the control call returned (rate limiting on) or raised a ControlException (off: the robot is
expected to abort), i.e. when libfranka itself did not fail.
"""
import argparse
import json
import sys

from panda_py import libfranka as lf


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("--limit-rate", choices=["on", "off"], required=True)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--step-at", type=int, default=100)
    ap.add_argument("--step-nm", type=float, default=5.0)
    ap.add_argument("--hold", type=int, default=30)
    a = ap.parse_args()
    out = {"peer": "panda-python", "libfranka": "0.9.2", "limit_rate": a.limit_rate}
    robot = lf.Robot(a.host)
    robot.read_once()
    n = [0]

    def cb(state, period):
        k = n[0]
        n[0] += 1
        tau = [0.0] * 7
        if a.step_at <= k < a.step_at + a.hold:
            tau[0] = a.step_nm
        t = lf.Torques(tau)
        if n[0] >= a.cycles:
            return lf.motion_finished(t)
        return t

    try:
        robot.control(cb, limit_rate=(a.limit_rate == "on"), cutoff_frequency=1000.0)
        out["result"] = "finished"
    except Exception as e:  # noqa: BLE001  panda-python raises RuntimeError for ControlException
        out["result"] = "control_exception"
        out["error"] = str(e)
        try:
            robot.automatic_error_recovery()
            out["recovered_mode"] = str(robot.read_once().robot_mode)
        except Exception as e2:  # noqa: BLE001
            out["recovery_error"] = str(e2)
    out["callbacks"] = n[0]
    print(json.dumps(out))
    return 0 if out["result"] in ("finished", "control_exception") else 1


if __name__ == "__main__":
    sys.exit(main())
