#!/usr/bin/env python3
"""Real v10 client (pylibfranka 0.21.3): joint position control with the robot's internal joint
impedance controller. Moves joint 7 by +DELTA rad along a cosine profile in 1 s, finishes, and
prints the start and end positions as JSON. Exit 0 when the motion finished cleanly.
"""
import json
import math
import sys
import time

import pylibfranka as fr


def main() -> int:
    host = sys.argv[1]
    delta = float(sys.argv[2]) if len(sys.argv) > 2 else 0.1
    r = fr.Robot(host, fr.RealtimeConfig.kIgnore)
    s0 = r.read_once()
    q0 = list(s0.q)
    ctrl = r.start_joint_position_control(fr.ControllerMode.JointImpedance)
    t = 0.0
    out = {"q0": q0}
    try:
        while True:
            state, period = ctrl.readOnce()
            t += period.to_sec()
            q = list(q0)
            a = min(t / 1.0, 1.0)
            q[6] += 0.5 * delta * (1.0 - math.cos(math.pi * a))
            cmd = fr.JointPositions(q)
            if a >= 1.0:
                cmd.motion_finished = True
                ctrl.writeOnce(cmd)
                break
            ctrl.writeOnce(cmd)
        time.sleep(0.3)
        s1 = r.read_once()
        out["result"] = "finished"
        out["q_end"] = list(s1.q)
    except fr.ControlException as e:
        out["result"] = "control_exception"
        out["error"] = str(e)
    print(json.dumps(out))
    return 0 if out["result"] == "finished" else 1


if __name__ == "__main__":
    sys.exit(main())
