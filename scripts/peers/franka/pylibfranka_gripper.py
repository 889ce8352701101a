#!/usr/bin/env python3
"""Real gripper client (pylibfranka 0.21.3) against a gripper server at HOST.

homing, move(0.05), grasp of the emulator's object, read_once; prints one JSON object.
Exit 0 when every step returned as expected (grasp succeeds with an object of --object width).
"""
import argparse
import json
import sys

import pylibfranka as fr


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("--object", type=float, default=0.03)
    a = ap.parse_args()
    g = fr.Gripper(a.host)
    out = {"server_version": int(g.server_version())}
    out["homing"] = bool(g.homing())
    out["move"] = bool(g.move(0.05, 0.1))
    out["grasp"] = bool(g.grasp(a.object, 0.1, 40.0, 0.005, 0.005))
    s = g.read_once()
    out["state"] = {"width": s.width, "max_width": s.max_width, "is_grasped": bool(s.is_grasped)}
    out["grasp_wrong"] = bool(g.grasp(a.object + 0.02, 0.1, 40.0, 0.005, 0.005))
    print(json.dumps(out))
    ok = out["homing"] and out["move"] and out["grasp"] and out["state"]["is_grasped"] and not out["grasp_wrong"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
