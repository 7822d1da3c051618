"""A flight log checked as a tool outside trackdrop would read it, with the mcap package and
jsonschema from PyPI (and protobuf, for Foxglove's well-known channels):

  mcap_check.py LOG

Every channel must have a schema that says something (a JSON Schema with typed, required
properties; a protobuf file descriptor set naming its message), and every message must
validate against it (JSON) or parse with it (protobuf). Prints one JSON summary line:
channels with their schema and message counts, the metadata records by name, and the
failures; exits 1 if there is any.
"""

import json
import sys

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def trivial_json_schema(schema):
    """A schema that validates anything an object could be is no schema."""
    properties = schema.get("properties", {})
    return not properties or not schema.get("required") or any(
        not p for p in properties.values()
    )


def protobuf_class(schema):
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def main(path):
    channels, failures, validators = {}, [], {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        # Values cut short: the summary says what is there, the test reads a few.
        metadata = {
            m.name: {k: v[:4000] for k, v in m.metadata.items()} for m in reader.iter_metadata()
        }
        for schema, channel, message in reader.iter_messages():
            entry = channels.setdefault(
                channel.topic,
                {"schema": schema.name if schema else None, "encoding": channel.message_encoding, "messages": 0},
            )
            entry["messages"] += 1
            if schema is None:
                failures.append(f"{channel.topic}: no schema")
                continue
            try:
                if schema.encoding == "jsonschema":
                    if channel.topic not in validators:
                        parsed = json.loads(schema.data)
                        if trivial_json_schema(parsed):
                            failures.append(f"{channel.topic}: trivial schema {schema.data[:80]!r}")
                        jsonschema.Draft202012Validator.check_schema(parsed)
                        validators[channel.topic] = jsonschema.Draft202012Validator(parsed)
                    validators[channel.topic].validate(json.loads(message.data))
                elif schema.encoding == "protobuf":
                    if channel.topic not in validators:
                        validators[channel.topic] = protobuf_class(schema)
                    parsed = validators[channel.topic].FromString(message.data)
                    if not parsed.ListFields():
                        failures.append(f"{channel.topic}: an empty {schema.name}")
                else:
                    failures.append(f"{channel.topic}: schema encoding {schema.encoding}")
            except (jsonschema.ValidationError, jsonschema.SchemaError, ValueError, KeyError) as e:
                failures.append(f"{channel.topic}: {str(e).splitlines()[0]}")
    # One line per kind of fault is enough to read.
    failures = sorted(set(failures))
    print(json.dumps({"channels": channels, "metadata": metadata, "failures": failures[:20]}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
