"""Reads a cellflow recording with the independent Python MCAP reader and decodes every channel.

Usage: python read_recording.py FILE.mcap
Protobuf channels decode through mcap-protobuf-support (from the schemas in the file), JSON
channels through json, and native `cellflow` channels through this file's own parse of the
cellflow envelope (magic, version, kind, total length, time stamp). Prints one JSON line with,
per topic, the count and a few decoded fields; exits non-zero on any failure.
"""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

ENVELOPE = struct.Struct("<4sHHQQII")


def decode_native(data):
    magic, version, kind, total_len, stamp, meta_len, sections = ENVELOPE.unpack_from(data, 0)
    if magic != b"CFLW" or version != 1 or total_len != len(data):
        raise ValueError(f"not a cellflow message: {magic!r} v{version} {total_len} of {len(data)} B")
    return {"kind": kind, "stamp": stamp, "sections": sections}


def main(path):
    protobuf = DecoderFactory()
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary"
        expected = summary.statistics.message_count
        decoders = {}
        for schema, channel, message in reader.iter_messages():
            entry = topics.setdefault(channel.topic, {"count": 0, "schema": schema.name if schema else ""})
            entry["count"] += 1
            if channel.message_encoding == "cellflow":
                entry["last"] = decode_native(message.data)
            elif channel.message_encoding == "json":
                entry["last_keys"] = sorted(json.loads(message.data))
            elif channel.message_encoding == "protobuf":
                decoder = decoders.get(channel.id)
                if decoder is None:
                    decoder = decoders[channel.id] = protobuf.decoder_for(channel.message_encoding, schema)
                decoded = decoder(message.data)
                if schema.name == "foxglove.RawImage":
                    assert len(decoded.data) == decoded.step * decoded.height, channel.topic
                    entry["last"] = [decoded.width, decoded.height, decoded.encoding]
                elif schema.name == "foxglove.SceneUpdate":
                    entry["last"] = [len(decoded.entities[0].triangles[0].indices)]
                elif schema.name == "foxglove.PointCloud":
                    assert len(decoded.data) % decoded.point_stride == 0, channel.topic
                    entry["last"] = [len(decoded.data) // decoded.point_stride]
                else:
                    entry["last"] = type(decoded).__name__
            else:
                raise ValueError(f"{channel.topic}: unknown message encoding {channel.message_encoding}")
            assert message.log_time > 0, f"{channel.topic}: log time 0"
        total = sum(t["count"] for t in topics.values())
        assert total == expected, f"read {total} messages, the summary says {expected}"
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    print(json.dumps({"messages": total, "topics": topics, "metadata": sorted(metadata)}))


if __name__ == "__main__":
    main(sys.argv[1])
