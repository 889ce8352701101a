#!/usr/bin/env python3
"""Real gripper clients against a gripper server at HOST: pylibfranka 0.21.3 (default) or
panda-python 1.1.1's libfranka 0.9.2 (--peer panda).

homing, move(0.05), grasp of the emulator's object, read_once, a grasp at the wrong width.
With panda-python (which releases the GIL) also a Stop from a second thread while a slow move
runs: stop returns True and the move raises "Command aborted!". Prints one JSON object; exit 0
when every step returned as expected.
"""
import argparse
import json
import sys
import threading
import time


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("--object", type=float, default=0.03)
    ap.add_argument("--peer", choices=["pylibfranka", "panda"], default="pylibfranka")
    a = ap.parse_args()
    if a.peer == "panda":
        from panda_py import libfranka as fr
    else:
        import pylibfranka as fr
    g = fr.Gripper(a.host)
    sv = g.server_version
    out = {"peer": a.peer, "server_version": int(sv() if callable(sv) else sv)}
    out["homing"] = bool(g.homing())
    out["move"] = bool(g.move(0.05, 0.1))
    out["grasp"] = bool(g.grasp(a.object, 0.1, 40.0, 0.005, 0.005))
    s = g.read_once()
    out["state"] = {"width": s.width, "max_width": s.max_width, "is_grasped": bool(s.is_grasped)}
    out["grasp_wrong"] = bool(g.grasp(a.object + 0.02, 0.1, 40.0, 0.005, 0.005))
    ok = (out["homing"] and out["move"] and out["grasp"] and out["state"]["is_grasped"]
          and not out["grasp_wrong"])
    if a.peer == "panda":
        g.move(0.08, 0.1)
        result = {}

        def slow_move():
            try:
                result["move"] = bool(g.move(0.0, 0.01))
            except Exception as e:  # noqa: BLE001  panda-python raises RuntimeError
                result["move"] = str(e)

        t = threading.Thread(target=slow_move)
        t0 = time.monotonic()
        t.start()
        time.sleep(0.3)
        out["stop"] = bool(g.stop())
        t.join(10.0)
        out["stopped_move"] = result.get("move")
        out["stop_elapsed_s"] = time.monotonic() - t0
        ok = ok and out["stop"] and "aborted" in str(out["stopped_move"]) and out["stop_elapsed_s"] < 2.0
    print(json.dumps(out))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
