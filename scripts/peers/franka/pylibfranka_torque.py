#!/usr/bin/env python3
"""Real FCI v10 client (pylibfranka 0.21.3, libfranka 0.21.3) against a robot at HOST.

Connects, reads one state, runs CYCLES zero-torque cycles with start_torque_control(), and finishes
cleanly. With --stall-at N --stall-ms M it sleeps M ms at cycle N and expects the robot to abort the
motion; then it runs automatic_error_recovery(). Prints one JSON object on stdout; exit 0 when the
run matched the expectation.
"""
import argparse
import json
import sys
import time

import pylibfranka as fr


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--stall-at", type=int, default=-1)
    ap.add_argument("--stall-ms", type=float, default=50.0)
    a = ap.parse_args()
    out = {"peer": "pylibfranka", "version": getattr(fr, "__version__", "0.21.3")}
    robot = fr.Robot(a.host, fr.RealtimeConfig.kIgnore)
    s = robot.read_once()
    out["first_state"] = {
        "time_ms": s.time.to_sec() * 1000.0,
        "robot_mode": str(s.robot_mode),
        "O_ddP_O": list(s.O_ddP_O),
        "q": list(s.q),
    }
    # Setters (must be accepted) and one that must be rejected.
    robot.set_collision_behavior([20.0] * 7, [20.0] * 7, [20.0] * 6, [20.0] * 6)
    robot.set_joint_impedance([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
    robot.set_cartesian_impedance([3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0])
    robot.set_load(0.0, [0.0, 0.0, 0.0], [0.0] * 9)
    try:
        robot.set_joint_impedance([-1.0] * 7)
        out["bad_setter"] = "accepted"
    except fr.CommandException as e:
        out["bad_setter"] = str(e)
    ctrl = robot.start_torque_control()
    periods = []
    cycles = 0
    zero = [0.0] * 7
    try:
        while cycles < a.cycles:
            state, period = ctrl.readOnce()
            periods.append(period.to_sec() * 1000.0)
            if cycles == a.stall_at:
                time.sleep(a.stall_ms / 1000.0)
            cycles += 1
            t = fr.Torques(zero)
            if cycles == a.cycles:
                t.motion_finished = True
            ctrl.writeOnce(t)
        # Let libfranka see the idle state and the Move success.
        time.sleep(0.05)
        final = robot.read_once()
        out["result"] = "finished"
        out["final_robot_mode"] = str(final.robot_mode)
    except fr.ControlException as e:
        out["result"] = "control_exception"
        out["error"] = str(e)
        try:
            robot.automatic_error_recovery()
            out["recovered_mode"] = str(robot.read_once().robot_mode)
        except Exception as e2:  # noqa: BLE001
            out["recovery_error"] = str(e2)
    out["cycles"] = cycles
    lost = sum(int(round(p)) - 1 for p in periods[1:] if p > 1.5)
    out["lost_by_period"] = lost
    print(json.dumps(out))
    expect_abort = a.stall_at >= 0
    if expect_abort:
        ok = out["result"] == "control_exception" and "communication_constraints_violation" in out.get("error", "")
    else:
        ok = out["result"] == "finished" and cycles == a.cycles
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
