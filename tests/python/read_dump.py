#!/usr/bin/env python3
"""Decode a stairsense dump with the public PyPI readers (mcap + mcap-ros2-support),
as a Python consumer or a ROS 2 tool would, and check it against what the Rust
side says about the same file (`stairsense inspect --json`).

Usage: read_dump.py DUMP.mcap [INSPECT.json]
Exits non-zero with a message on the first disagreement.
"""
import json
import sys
from collections import defaultdict

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

PFNC_BITS = {0x01080001: 8, 0x01100003: 16, 0x01100005: 16, 0x01100007: 16,
             0x010C0006: 12, 0x010C0047: 12, 0x011000B8: 16}


def fail(msg):
    print(f"read_dump: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    if len(sys.argv) < 2:
        fail("usage: read_dump.py DUMP.mcap [INSPECT.json]")
    path = sys.argv[1]
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        if header.profile != "ros2":
            fail(f"profile {header.profile!r}, expected 'ros2'")
        meta_records = {m.name: m.metadata for m in reader.iter_metadata()}
        version = meta_records.get("stairsense", {}).get("format_version", "")
        if not version.startswith("1."):
            fail(f"format_version {version!r}")
        pending = {}
        frames = defaultdict(int)
        last_seq = {}
        truth = 0
        dense = 0
        first_depth = None
        factory = DecoderFactory()
        decoders = {}
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            if topic == "/truth/frame":
                t = json.loads(message.data)
                assert "world_from_pol" in t and "label" in t, t.keys()
                truth += 1
                continue
            if topic in ("/truth/depth", "/truth/normals"):
                dense += topic == "/truth/depth"
                continue
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            decoded = decoders[channel.id](message.data)
            stream, leaf = topic.strip("/").split("/", 1)
            if leaf == "frame_meta":
                pending[stream] = decoded
            elif leaf == "image_raw":
                m = pending.pop(stream, None)
                if m is None:
                    fail(f"{topic}: image without frame_meta")
                if (decoded.width, decoded.height) != (m.width, m.height):
                    fail(f"{topic}: {decoded.width}x{decoded.height} vs meta {m.width}x{m.height}")
                bits = PFNC_BITS.get(m.pfnc)
                if bits is None:
                    fail(f"{topic}: unknown PFNC 0x{m.pfnc:08X}")
                want = m.width * m.height * bits // 8
                if len(decoded.data) != want:
                    fail(f"{topic} seq {m.seq}: {len(decoded.data)} bytes, expected {want}")
                if stream in last_seq and m.seq <= last_seq[stream]:
                    fail(f"{topic}: seq {m.seq} after {last_seq[stream]}")
                last_seq[stream] = m.seq
                if decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec != m.host_rx_ns:
                    fail(f"{topic} seq {m.seq}: header stamp differs from host_rx_ns")
                if stream.startswith("pol_") and not m.has_mosaic:
                    fail(f"{topic}: polarization frame without mosaic layout")
                if stream == "tof_depth" and first_depth is None:
                    first_depth = np.frombuffer(bytes(decoded.data), dtype="<u2").reshape(m.height, m.width)
                frames[stream] += 1
            elif leaf == "camera_info":
                if decoded.k[0] <= 0:
                    fail(f"{topic}: fx {decoded.k[0]}")
    summary = {"format_version": version, "frames": dict(frames), "truth_frames": truth, "dense_frames": dense}
    if first_depth is not None:
        valid = first_depth[first_depth > 0]
        summary["first_depth_median_mm"] = float(np.median(valid)) if valid.size else 0.0
    print(json.dumps(summary, sort_keys=True))
    if len(sys.argv) > 2:
        with open(sys.argv[2]) as f:
            rust = json.load(f)
        for stream, s in rust["streams"].items():
            if frames.get(stream, 0) != s["frames"]:
                fail(f"{stream}: python read {frames.get(stream, 0)} frames, Rust {s['frames']}")
        if set(frames) != set(rust["streams"]):
            fail(f"streams differ: python {sorted(frames)}, Rust {sorted(rust['streams'])}")
        if rust.get("truth") and rust["truth"]["frames_with_truth"] != truth:
            fail(f"truth frames: python {truth}, Rust {rust['truth']['frames_with_truth']}")
    print("read_dump: OK")


if __name__ == "__main__":
    main()
