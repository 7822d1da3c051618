"""A ground client that knows nothing of trackdrop's types: it asks the vehicle for its
message schema (the queryable `trackdrop/<vehicle>/schema`), then decodes every sample under
the vehicle's key prefix by the type its encoding names (`trackdrop/bincode;<Type>;v<N>`),
with eclipse-zenoh from PyPI and the schema alone: no per-type code.

  schema_client.py ENDPOINT VEHICLE TIMEOUT_S TOPIC...

Prints `schema <n> types` once it has the schema, then one JSON line per topic, the first
message decoded on it; exits 0 once every TOPIC is decoded, 1 if time runs out first, 2 on a
sample that does not decode (each such sample is printed).
"""

import json
import struct
import sys
import time

import zenoh

from fingerprint import fnv1a32

# What the schema's primitive names mean, as Python's struct codes (little-endian is the
# schema's `byte_order`, checked below).
PRIMITIVES = {
    "BOOL": "?", "U8": "B", "I8": "b", "U16": "H", "I16": "h", "U32": "I", "I32": "i",
    "U64": "Q", "I64": "q", "F32": "f", "F64": "d", "CHAR": "I",
}


class Decoder:
    def __init__(self, schema):
        if schema["wire"]["byte_order"] != "little-endian":
            raise ValueError(f"byte order {schema['wire']['byte_order']}")
        self.schema = schema
        self.types = schema["types"]
        self.rules = schema["wire"]

    def primitive(self, name, data, at):
        code = "<" + PRIMITIVES[name]
        return struct.unpack_from(code, data, at)[0], at + struct.calcsize(code)

    def value(self, fmt, data, at):
        if isinstance(fmt, str):
            if fmt == "UNIT":
                return None, at
            if fmt in ("STR", "BYTES"):
                n, at = self.primitive(self.rules["length"], data, at)
                raw = bytes(data[at : at + n])
                if len(raw) != n:
                    raise ValueError("truncated")
                return (raw.decode() if fmt == "STR" else list(raw)), at + n
            return self.primitive(fmt, data, at)
        (kind, inner), = fmt.items()
        if kind == "TYPENAME":
            return self.container(self.types[inner], data, at)
        if kind == "OPTION":
            tag, at = self.primitive(self.rules["option_tag"], data, at)
            return (None, at) if tag == 0 else self.value(inner, data, at)
        if kind == "SEQ":
            n, at = self.primitive(self.rules["length"], data, at)
            return self.items([inner] * n, data, at)
        if kind == "TUPLEARRAY":
            return self.items([inner["CONTENT"]] * inner["SIZE"], data, at)
        if kind == "TUPLE":
            return self.items(inner, data, at)
        raise ValueError(f"format {kind} is not in the schema's wire rules")

    def items(self, formats, data, at):
        out = []
        for f in formats:
            v, at = self.value(f, data, at)
            out.append(v)
        return out, at

    def container(self, container, data, at):
        if container == "UNITSTRUCT":
            return None, at
        (kind, inner), = container.items()
        if kind == "STRUCT":
            out = {}
            for field in inner:
                (name, fmt), = field.items()
                out[name], at = self.value(fmt, data, at)
            return out, at
        if kind == "ENUM":
            tag, at = self.primitive(self.rules["enum_tag"], data, at)
            (name, variant), = inner[str(tag)].items()
            if variant == "UNIT":
                return name, at
            payload, at = self.value(variant.get("NEWTYPE", "UNIT"), data, at)
            return {name: payload}, at
        if kind == "NEWTYPESTRUCT":
            return self.value(inner, data, at)
        if kind == "TUPLESTRUCT":
            return self.items(inner, data, at)
        raise ValueError(f"container {kind}")

    def decode(self, encoding, payload):
        mime, type_name, version = encoding.split(";")
        if mime != self.schema["encoding"] or version != f"v{self.schema['schema_version']}":
            raise ValueError(f"encoding {encoding} is not this schema's")
        at = 0
        envelope = {}
        for field in self.rules["envelope"]:
            (name, fmt), = field.items()
            envelope[name], at = self.primitive(fmt, payload, at)
        if envelope["schema_version"] != self.schema["schema_version"]:
            raise ValueError(f"envelope version {envelope['schema_version']}")
        if envelope["type_fingerprint"] != fnv1a32("trackdrop::" + type_name):
            raise ValueError(f"envelope is not a {type_name}")
        message, end = self.container(self.types[type_name], payload, at)
        if end != len(payload):
            raise ValueError(f"{len(payload) - end} bytes left after a {type_name}")
        return type_name, message


def plain(value):
    """NaN and the infinities (unset fields) as null, so that any JSON reader takes the line."""
    if isinstance(value, float) and value != value or value in (float("inf"), float("-inf")):
        return None
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def open_session(endpoint, deadline):
    """A client session, once the vehicle's router listens (it may still be starting)."""
    while True:
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        try:
            return zenoh.open(config)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def fetch_schema(session, key, deadline):
    # The gateway may not be up yet: ask until it answers.
    while time.monotonic() < deadline:
        for reply in session.get(key, timeout=2.0):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        time.sleep(0.2)
    return None


def main(endpoint, vehicle, timeout_s, topics):
    deadline = time.monotonic() + timeout_s
    session = open_session(endpoint, deadline)
    prefix = f"trackdrop/{vehicle}/"
    schema = fetch_schema(session, prefix + "schema", deadline)
    if schema is None:
        print("no schema", flush=True)
        return 1
    decoder = Decoder(schema)
    print(f"schema {len(schema['types'])} types", flush=True)
    subscriber = session.declare_subscriber(prefix + "**")
    wanted, failed, decoded = set(topics), 0, 0
    while wanted and time.monotonic() < deadline:
        sample = subscriber.try_recv()
        if sample is None:
            time.sleep(0.005)
            continue
        topic = str(sample.key_expr)[len(prefix):]
        try:
            type_name, message = decoder.decode(str(sample.encoding), sample.payload.to_bytes())
        except (ValueError, KeyError, struct.error, UnicodeDecodeError) as e:
            print(f"undecodable {topic} ({sample.encoding}): {e!r}", flush=True)
            failed += 1
            continue
        decoded += 1
        if topic in wanted:
            wanted.discard(topic)
            print(json.dumps({"topic": topic, "type": type_name, "message": plain(message)}), flush=True)
    print(f"decoded {decoded}, failed {failed}, missing {sorted(wanted)}", flush=True)
    session.close()
    return 2 if failed else (1 if wanted else 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4:]))
