"""Real pynetft 2.1.3 client against a Net F/T (here: the project's emulator).

Discovers the calibration over HTTP (netftapi2.xml), streams N samples, asks for a bias,
streams N more, closes (pynetft sends stop). Prints one JSON object per line:
  {"phase": "before"|"after", "rdt_sequence", "ft_sequence", "status", "raw", "force", "torque"}
then {"health": {...}} and {"done": true}. Exit code 0 on success.
Usage: python pynetft_peer.py HOST [HTTP_PORT] [RDT_PORT] [N]
"""
import json
import sys
import time

import pynetft


def main() -> int:
    host = sys.argv[1]
    http_port = int(sys.argv[2]) if len(sys.argv) > 2 else 80
    rdt_port = int(sys.argv[3]) if len(sys.argv) > 3 else 49152
    n = int(sys.argv[4]) if len(sys.argv) > 4 else 20
    config = pynetft.Config(sensor_host=host, http_port=http_port, rdt_port=rdt_port)

    def dump(phase, s):
        print(json.dumps({
            "phase": phase,
            "rdt_sequence": s.rdt_sequence,
            "ft_sequence": s.ft_sequence,
            "status": s.status,
            "raw": list(s.raw_wrench),
            "force": list(s.force),
            "torque": list(s.torque),
            "force_unit": str(s.force_unit.value),
            "torque_unit": str(s.torque_unit.value),
        }), flush=True)

    with pynetft.Client(config) as client:
        if not client.wait_for_first_sample(3.0):
            print(json.dumps({"error": "no first sample"}), flush=True)
            return 1
        it = client.samples(timeout=2.0)
        for _ in range(n):
            dump("before", next(it))
        client.bias()
        # Let the bias take effect and the restarted stream flow.
        time.sleep(0.1)
        it = client.samples(timeout=2.0)
        for _ in range(n):
            dump("after", next(it))
        h = client.health()
        print(json.dumps({"health": {
            "state": str(h.state.value),
            "fault_code": str(h.fault_code.value),
            "lost_count": h.lost_count,
            "malformed_count": h.malformed_count,
            "received_count": h.received_count,
        }}), flush=True)
    print(json.dumps({"done": True}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
