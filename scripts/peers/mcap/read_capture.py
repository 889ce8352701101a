#!/usr/bin/env python3
"""Reads a bridge capture with Foxglove's reference Python packages (mcap, mcap-protobuf-support),
decodes every message of every channel with the schema embedded in the file, and prints one JSON
object: per topic the schema name, the messages read, the messages decoded into that schema's
type, and the wrapping (mod 2^64) sum of their
`monotonic_ns` fields (0 for schemas without one); plus the file summary's message counts.

Usage: read_capture.py FILE.mcap
Exit status 0 when every message decoded, 1 otherwise (the JSON still lists the errors).
"""
import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path: str) -> int:
    channels = {}
    errors = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        summary_counts = {}
        if summary is not None and summary.statistics is not None:
            for cid, n in summary.statistics.channel_message_counts.items():
                summary_counts[summary.channels[cid].topic] = n
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            c = channels.setdefault(
                channel.topic,
                {
                    "schema": schema.name if schema else "",
                    "message_encoding": channel.message_encoding,
                    "messages": 0,
                    "decoded": 0,
                    "monotonic_ns_sum": 0,
                },
            )
            c["messages"] += 1
            if decoded.DESCRIPTOR.full_name != c["schema"]:
                errors.append(f"{channel.topic}: decoded as {decoded.DESCRIPTOR.full_name}")
                continue
            c["decoded"] += 1
            mono = getattr(decoded, "monotonic_ns", None)
            if isinstance(mono, int):
                c["monotonic_ns_sum"] = (c["monotonic_ns_sum"] + mono) % (1 << 64)
    print(json.dumps({"channels": channels, "summary_counts": summary_counts, "errors": errors}))
    return 0 if not errors else 1


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
