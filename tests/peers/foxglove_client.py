"""A Foxglove WebSocket client written from the protocol's specification (foxglove/ws-protocol,
v1: JSON text frames for `serverInfo`, `advertise` and `subscribe`; binary `Message Data`
frames of opcode 0x01, u32 subscription id, u64 log time, payload), with `websockets` from
PyPI, decoding what it receives with the advertised schemas alone: JSON validated with
jsonschema, protobuf parsed with the advertised file descriptor set.

  foxglove_client.py URL TIMEOUT_S TOPIC...

Subscribes to every channel it is offered and waits for one decoded message on each TOPIC.
Prints one JSON summary line (the subprotocol, serverInfo's name, the advertised channels,
and a decoded sample per topic) and exits 0 when each TOPIC was decoded, 1 otherwise.
"""

import base64
import json
import struct
import sys
import time

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from websockets.sync.client import connect

# The specification's subprotocol, and the SDK's name for the same protocol.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def protobuf_class(name, schema_b64):
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decoder(channel):
    if channel["encoding"] == "json" and channel.get("schemaEncoding") == "jsonschema":
        validator = jsonschema.Draft202012Validator(json.loads(channel["schema"]))

        def decode(payload):
            value = json.loads(payload)
            validator.validate(value)
            return value

        return decode
    if channel["encoding"] == "protobuf":
        cls = protobuf_class(channel["schemaName"], channel["schema"])
        return lambda payload: json_format.MessageToDict(cls.FromString(payload))
    raise ValueError(f"{channel['topic']}: encoding {channel['encoding']}")


def main(url, timeout_s, wanted):
    deadline = time.monotonic() + timeout_s
    summary = {"channels": {}, "decoded": {}, "errors": []}
    while True:
        try:
            ws = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=5, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    summary["subprotocol"] = ws.subprotocol
    channels, subscriptions, next_id = {}, {}, 1
    with ws:
        while set(wanted) - set(summary["decoded"]) and time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=1.0)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "serverInfo":
                    summary["server"] = message["name"]
                elif message["op"] == "advertise":
                    new = []
                    for channel in message["channels"]:
                        channels[channel["id"]] = channel
                        summary["channels"][channel["topic"]] = channel["schemaName"]
                        subscriptions[next_id] = (channel, decoder(channel))
                        new.append({"id": next_id, "channelId": channel["id"]})
                        next_id += 1
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            subscription, _log_time = struct.unpack_from("<IQ", frame, 1)
            channel, decode = subscriptions[subscription]
            try:
                value = decode(frame[13:])
            except Exception as e:  # noqa: BLE001 - every failure is reported, none hidden
                summary["errors"].append(f"{channel['topic']}: {e!r}"[:300])
                continue
            if isinstance(value, dict) and len(str(value.get("data", ""))) > 64:
                value["data"] = f"{len(value['data'])} characters"
            summary["decoded"].setdefault(channel["topic"], value)
    print(json.dumps(summary, default=str))
    missing = set(wanted) - set(summary["decoded"])
    return 1 if missing or summary["errors"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], float(sys.argv[2]), sys.argv[3:]))
