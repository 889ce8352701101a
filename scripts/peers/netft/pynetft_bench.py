"""pynetft 2.1.3 receiving a Net F/T RDT stream for a fixed time: the pynetft side of
drivers/examples/netft_bench.rs (which starts the emulator and runs this script).

Streams from HOST (calibration over HTTP, like pynetft_peer.py), waits for the first
sample, then for SECONDS consumes samples through the iterator API (the default queue of
1, i.e. latest value, like our driver's watch channel) and measures over exactly that
window: pynetft's native received/lost counts (RDT sequence gaps), the samples the Python
loop saw, and this process's CPU time (getrusage RUSAGE_SELF: all threads, native included).
Prints one JSON object. Exit code 0 on success.
Usage: python pynetft_bench.py HOST HTTP_PORT RDT_PORT SECONDS [QUEUE_SIZE]
"""
import json
import resource
import sys
import time

import pynetft


def cpu() -> tuple[float, float]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime


def main() -> int:
    host = sys.argv[1]
    http_port = int(sys.argv[2])
    rdt_port = int(sys.argv[3])
    seconds = float(sys.argv[4])
    queue_size = int(sys.argv[5]) if len(sys.argv) > 5 else 1
    config = pynetft.Config(sensor_host=host, http_port=http_port, rdt_port=rdt_port)
    with pynetft.Client(config, queue_size=queue_size) as client:
        if not client.wait_for_first_sample(3.0):
            print(json.dumps({"error": "no first sample"}), flush=True)
            return 1
        it = client.samples(timeout=1.0)
        h0 = client.health()
        (u0, s0), t0 = cpu(), time.monotonic()
        seen = 0
        first = last = None
        while time.monotonic() - t0 < seconds:
            s = next(it)
            seen += 1
            if first is None:
                first = s.rdt_sequence
            last = s.rdt_sequence
        (u1, s1), t1 = cpu(), time.monotonic()
        h1 = client.health()
    print(json.dumps({
        "client": "pynetft 2.1.3",
        "queue_size": queue_size,
        "wall_s": t1 - t0,
        "cpu_user_s": u1 - u0,
        "cpu_sys_s": s1 - s0,
        "received": h1.received_count - h0.received_count,
        "lost": h1.lost_count - h0.lost_count,
        "out_of_order": h1.out_of_order_count - h0.out_of_order_count,
        "duplicates": h1.duplicate_count - h0.duplicate_count,
        "python_queue_dropped": h1.python_queue_dropped_count - h0.python_queue_dropped_count,
        "seen_by_python": seen,
        "first_rdt_sequence": first,
        "last_rdt_sequence": last,
        "reconnects": h1.reconnect_count - h0.reconnect_count,
        "state": str(h1.state.value),
    }), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
