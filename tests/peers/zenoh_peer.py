"""A Zenoh peer written against eclipse-zenoh from PyPI, with its own decoder and encoder of
trackdrop's wire format (docs/messages.md), as a ground client would be.

  zenoh_peer.py listen ENDPOINT KEY COUNT TIMEOUT_S   prints each Ping received as a JSON line
  zenoh_peer.py put ENDPOINT KEY TIMEOUT_S SEQ...     sends garbage, then valid Pings, repeatedly
"""

import json
import struct
import sys
import time

import zenoh

from fingerprint import fnv1a32

VERSION = 5


PING = fnv1a32("trackdrop::Ping")


def encode_ping(stamp_ns, seq, source, origin_ns, origin_seq):
    envelope = struct.pack("<HIH", VERSION, PING, 0)
    name = source.encode()
    return envelope + struct.pack("<QQQ", stamp_ns, seq, len(name)) + name + struct.pack("<QQ", origin_ns, origin_seq)


def decode_ping(payload):
    version, fingerprint, _ = struct.unpack_from("<HIH", payload, 0)
    if version != VERSION or fingerprint != PING:
        raise ValueError(f"not a v{VERSION} Ping: version {version}, fingerprint {fingerprint:#x}")
    stamp_ns, seq, name_len = struct.unpack_from("<QQQ", payload, 8)
    name = payload[32 : 32 + name_len].decode()
    origin_ns, origin_seq = struct.unpack_from("<QQ", payload, 32 + name_len)
    if 48 + name_len != len(payload):
        raise ValueError("trailing bytes")
    return {"stamp_ns": stamp_ns, "seq": seq, "source": name, "origin_ns": origin_ns, "origin_seq": origin_seq}


def open_session(endpoint):
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(config)


def listen(endpoint, key, count, timeout_s):
    session = open_session(endpoint)
    subscriber = session.declare_subscriber(key)
    print("ready", flush=True)
    deadline = time.monotonic() + timeout_s
    seen = 0
    while seen < count and time.monotonic() < deadline:
        sample = subscriber.try_recv()
        if sample is None:
            time.sleep(0.005)
            continue
        print(json.dumps(decode_ping(sample.payload.to_bytes())), flush=True)
        seen += 1
    session.close()
    return 0 if seen >= count else 1


def put(endpoint, key, timeout_s, seqs):
    session = open_session(endpoint)
    malformed = [
        b"",
        b"\x01\x00garbage",
        struct.pack("<HIH", 99, PING, 0) + b"\x00" * 40,  # another schema version
        encode_ping(1, 2, "ground", 3, 4)[:-3],  # truncated
    ]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for payload in malformed:
            session.put(key, payload)
        for seq in seqs:
            session.put(key, encode_ping(1_000 + seq, seq, "ground", 7_000 + seq, 9_000 + seq))
        time.sleep(0.1)
    session.close()
    return 0


if __name__ == "__main__":
    mode, endpoint, key = sys.argv[1:4]
    if mode == "listen":
        sys.exit(listen(endpoint, key, int(sys.argv[4]), float(sys.argv[5])))
    if mode == "put":
        sys.exit(put(endpoint, key, float(sys.argv[4]), [int(s) for s in sys.argv[5:]]))
    sys.exit(f"unknown mode {mode}")
