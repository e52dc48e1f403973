"""Reads a flight recording with the Python `mcap` reader and decodes every CDR message with `rosbags`,
using only the `ros2msg` schema text stored in the file (what Foxglove does). Prints per-channel counts
as JSON: {"<asyncshield.channel>": [topic, schema name, messages, messages that do not decode]} (a
recording holds what arrived, malformed inputs included).

Usage: .venv/bin/python crates/daemon/tests/read_recording.py FILE.mcap
"""

import json
import sys

from mcap.reader import make_reader
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

SEPARATOR = "=" * 80 + "\n"


def register(store, name, text):
    """Registers a type and each dependency section (`MSG: pkg/Name`) of its ros2msg schema."""
    sections = text.split(SEPARATOR)
    types = dict(get_types_from_msg(sections[0], name))
    for section in sections[1:]:
        header, _, body = section.partition("\n")
        package, short = header.removeprefix("MSG: ").split("/")
        types.update(get_types_from_msg(body, f"{package}/msg/{short}"))
    store.register(types)


def main(path):
    store = get_typestore(Stores.EMPTY)
    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema in reader.get_summary().schemas.values():
            assert schema.encoding == "ros2msg", schema.encoding
            register(store, schema.name, schema.data.decode())
        for schema, channel, message in reader.iter_messages():
            key = channel.metadata["asyncshield.channel"]
            entry = counts.setdefault(key, [channel.topic, schema.name if schema else None, 0, 0])
            entry[2] += 1
            try:
                if channel.message_encoding == "cdr":
                    store.deserialize_cdr(message.data, schema.name)
                else:
                    json.loads(message.data)
            except (SerdeError, ValueError):
                entry[3] += 1
    print(json.dumps(counts, sort_keys=True))


if __name__ == "__main__":
    main(sys.argv[1])
