"""Reads an aip MCAP recording with the `mcap` package from PyPI (an independent reader) and
prints, as JSON: messages per channel, each channel's schema name and encodings, the schema and message encodings used, the steps of the
task/handover messages, the file's summary statistics and its metadata records."""

import json
import sys

from mcap.reader import make_reader


def main(path):
    counts = {}
    schema_encodings = set()
    message_encodings = set()
    steps = []
    channels = {}
    last_log_time = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            last_log_time[channel.topic] = max(last_log_time.get(channel.topic, 0), message.log_time)
            channels[channel.topic] = {
                "schema_name": schema.name if schema is not None else None,
                "schema_encoding": schema.encoding if schema is not None else None,
                "message_encoding": channel.message_encoding,
            }
            if schema is not None:
                schema_encodings.add(schema.encoding)
                json.loads(schema.data)  # every schema is JSON
            message_encodings.add(channel.message_encoding)
            value = json.loads(message.data)  # every message is JSON
            if channel.topic.endswith("/task/handover"):
                steps.append(value["step"])
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    stats = summary.statistics if summary else None
    print(json.dumps({
        "counts": counts,
        "channels": channels,
        "last_log_time_ns": last_log_time,
        "schema_encodings": sorted(schema_encodings),
        "message_encodings": sorted(message_encodings),
        "handover_steps": sorted(steps),
        "message_count": stats.message_count if stats else None,
        "channel_count": stats.channel_count if stats else None,
        "metadata": metadata,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
