#!/usr/bin/env python3
"""Real v10 client (pylibfranka 0.21.3): connects, exercises the setters (one invalid), builds
libfranka's client-side model (Pinocchio) from the URDF the robot sent in GetRobotModel and
prints its gravity torques at the current state as JSON.

(In pylibfranka 0.21.3 `load_model()` crashed in some call orders within a longer script;
this order, read_once right before load_model, is the one that works reliably here.)
"""
import json
import sys

import pylibfranka as fr


def main() -> int:
    host = sys.argv[1]
    r = fr.Robot(host, fr.RealtimeConfig.kIgnore)
    out = {}
    r.set_collision_behavior([20.0] * 7, [20.0] * 7, [20.0] * 6, [20.0] * 6)
    r.set_joint_impedance([3000.0] * 7)
    r.set_cartesian_impedance([3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0])
    r.set_load(0.0, [0.0, 0.0, 0.0], [0.0] * 9)
    try:
        r.set_joint_impedance([-1.0] * 7)
        out["bad_setter"] = "accepted"
    except fr.CommandException as e:
        out["bad_setter"] = str(e)
    s = r.read_once()
    m = r.load_model()
    out["q"] = list(s.q)
    out["gravity"] = list(m.gravity(s))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
