"""Independent peer for the Net F/T CAN emulator: python-can's socketcan interface.

Sends a short-data request (0x02) on the base id and checks the two replies (base+5, base+6,
little-endian int16 per the Net F/T manual §15) against the expected counts. Then biases (0x04)
and checks that the next sample reads zero. Exit 0 on success; prints what differed otherwise.
"""

import argparse
import struct
import sys

import can


def request_short(bus, base, timeout):
    bus.send(can.Message(arbitration_id=base, data=[0x02], is_extended_id=base > 0x7FF))
    replies = {}
    while len(replies) < 2:
        msg = bus.recv(timeout)
        if msg is None:
            sys.exit(f"timeout waiting for short data (got ids {sorted(replies)})")
        if msg.arbitration_id in (base + 5, base + 6):
            replies[msg.arbitration_id] = bytes(msg.data)
    fx, tx, fy, ty = struct.unpack("<4h", replies[base + 5])
    fz, tz, status, sample = struct.unpack("<2h2H", replies[base + 6])
    return [fx, fy, fz, tx, ty, tz], status, sample


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iface", default="vcan0")
    ap.add_argument("--base", type=lambda s: int(s, 0), required=True)
    ap.add_argument("--expect", required=True, help="Fx,Fy,Fz,Tx,Ty,Tz counts")
    ap.add_argument("--timeout", type=float, default=5.0)
    args = ap.parse_args()
    expect = [int(v) for v in args.expect.split(",")]
    with can.Bus(interface="socketcan", channel=args.iface) as bus:
        counts, status, first_sample = request_short(bus, args.base, args.timeout)
        if counts != expect:
            sys.exit(f"short data {counts} != expected {expect}")
        bus.send(can.Message(arbitration_id=args.base, data=[0x04], is_extended_id=args.base > 0x7FF))
        counts, _, second_sample = request_short(bus, args.base, args.timeout)
        if counts != [0] * 6:
            sys.exit(f"after bias: {counts} != zeros")
        if second_sample != (first_sample + 1) & 0xFFFF:
            sys.exit(f"sample number {first_sample} then {second_sample}")
    print(f"python-can peer ok: status {status:#06x}, samples {first_sample},{second_sample}")


if __name__ == "__main__":
    main()
