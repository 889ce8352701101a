#!/usr/bin/env python3
"""franka-rs 0.4.0 (pure-Rust FCI client, Python bindings `import franka`) against a robot at HOST.

`franka.Robot(HOST, realtime='ignore')` tries FCI v10 first; a v5-only robot rejects that Connect
with its own version 5 and franka-rs reconnects as v5. Then: read one state, run a joint target
loop (`joint_targets`, the crate's own joint impedance torques at 1 kHz on a Rust thread) that
holds the current pose for HOLD_S seconds, nudges joint 7 by DQ7 rad, and stops (Move finished).
Prints one JSON object; exit 0 when the loop ran and ended cleanly.
"""
import argparse
import json
import sys
import time

import franka


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("--hold-s", type=float, default=1.0)
    ap.add_argument("--dq7", type=float, default=0.02)
    a = ap.parse_args()
    out = {"peer": "franka-rs", "version": franka.__version__}
    robot = franka.Robot(a.host, realtime="ignore")
    out["fci_version"] = robot.fci_version
    s = robot.read_once()
    out["first_state"] = {"robot_mode": s.robot_mode, "q": list(map(float, s.q)), "time": s.time}
    q0 = [float(v) for v in s.q]
    states = 0
    try:
        with robot.joint_targets(fraction=0.2) as arm:
            t0 = time.monotonic()
            moved = False
            while time.monotonic() - t0 < a.hold_s:
                st = arm.state()
                states += 1
                if not moved and time.monotonic() - t0 > a.hold_s / 3:
                    arm.move_by([0.0] * 6 + [a.dq7])
                    moved = True
                time.sleep(0.01)
            out["running_before_stop"] = bool(arm.running)
            out["target"] = [float(v) for v in arm.target()]
            mid = arm.state()
            out["mode_during"] = mid.robot_mode
            out["success_rate_during"] = float(mid.control_command_success_rate)
            out["stop_result"] = str(arm.stop())
        out["result"] = "finished"
    except franka.FrankaError as e:
        out["result"] = "error"
        out["error"] = f"{type(e).__name__}: {e}"
    time.sleep(0.05)
    s = robot.read_once()
    out["final_mode"] = s.robot_mode
    out["q_end"] = [float(v) for v in s.q]
    out["dq7_moved"] = float(s.q[6]) - q0[6]
    out["polls"] = states
    print(json.dumps(out))
    return 0 if out["result"] == "finished" else 1


if __name__ == "__main__":
    sys.exit(main())
