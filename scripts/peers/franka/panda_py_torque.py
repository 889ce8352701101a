#!/usr/bin/env python3
"""Real FCI v5 client (panda-python 1.1.1, libfranka 0.9.2) against a robot at HOST.

Uses libfranka's callback API Robot.control(callback, limit_rate=True, cutoff_frequency=100):
CYCLES zero-torque callbacks, then motion_finished. With --stall-at N the callback sleeps
--stall-ms at cycle N and the robot must abort with communication_constraints_violation.
Prints one JSON object; exit 0 when the run matched the expectation.
"""
import argparse
import json
import sys
import time

from panda_py import libfranka as lf


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--stall-at", type=int, default=-1)
    ap.add_argument("--stall-ms", type=float, default=50.0)
    a = ap.parse_args()
    out = {"peer": "panda-python", "libfranka": "0.9.2"}
    robot = lf.Robot(a.host)
    s = robot.read_once()
    out["first_state"] = {"robot_mode": str(s.robot_mode), "q": list(s.q), "time_ms": s.time.to_msec()}
    robot.set_collision_behavior([20.0] * 7, [20.0] * 7, [20.0] * 7, [20.0] * 7,
                                 [20.0] * 6, [20.0] * 6, [20.0] * 6, [20.0] * 6)
    robot.set_joint_impedance([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
    robot.set_cartesian_impedance([3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0])
    try:
        robot.set_cartesian_impedance([-1.0] * 6)
        out["bad_setter"] = "accepted"
    except Exception as e:  # noqa: BLE001
        out["bad_setter"] = str(e)
    # v5: the emulator has no model library to send; libfranka must report the error.
    try:
        robot.load_model()
        out["load_model"] = "loaded"
    except Exception as e:  # noqa: BLE001
        out["load_model"] = str(e)
    n = [0]

    def cb(state, period):
        if n[0] == a.stall_at:
            time.sleep(a.stall_ms / 1000.0)
        n[0] += 1
        t = lf.Torques([0.0] * 7)
        if n[0] >= a.cycles:
            return lf.motion_finished(t)
        return t

    try:
        robot.control(cb)
        out["result"] = "finished"
        out["final_robot_mode"] = str(robot.read_once().robot_mode)
    except Exception as e:  # noqa: BLE001  panda-python raises RuntimeError for ControlException
        out["result"] = "control_exception"
        out["error"] = str(e)
        try:
            robot.automatic_error_recovery()
            out["recovered_mode"] = str(robot.read_once().robot_mode)
        except Exception as e2:  # noqa: BLE001
            out["recovery_error"] = str(e2)
    out["cycles"] = n[0]
    print(json.dumps(out))
    if a.stall_at >= 0:
        ok = out["result"] == "control_exception" and "communication_constraints_violation" in out.get("error", "")
    else:
        ok = out["result"] == "finished" and n[0] >= a.cycles
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
