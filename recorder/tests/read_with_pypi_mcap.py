#!/usr/bin/env python3
"""Reads an Echelon recording with the PyPI `mcap` package and checks it against expectations.

Usage: read_with_pypi_mcap.py RECORDING.mcap EXPECTED.json

EXPECTED.json: {"channels": {"<topic>": {"schema_name": "...", "schema_encoding": "jsonschema",
"message_encoding": "json", "count": N}, ...}, "require_summary": true}

Checks: every expected topic is there with that schema name and encodings and exactly `count`
messages, no other topic, every message decodes as JSON with `frame` and `time_s`, log_time is
time_s in ns (a `foxglove.*` message: log_time is its `{sec, nsec}` timestamp); with require_summary, the summary's statistics agree. Exit 0 when all hold.
Needs: python3 -m pip install mcap   (pulls in zstandard and lz4 for compressed chunks)
"""
import json
import sys

from mcap.reader import make_reader


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path, encoding="utf-8") as f:
        expected = json.load(f)
    want = expected["channels"]
    errors = []
    counts = {}
    channels = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if expected.get("require_summary") and summary is None:
            errors.append("no summary section")
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            channels[topic] = (schema.name if schema else "", schema.encoding if schema else "",
                               channel.message_encoding)
            counts[topic] = counts.get(topic, 0) + 1
            try:
                body = json.loads(message.data)
            except ValueError as e:
                errors.append(f"{topic}: message {counts[topic]} is not JSON: {e}")
                continue
            if schema is not None and schema.name.startswith("foxglove."):
                # Foxglove's well-known schemas: log_time is the message's {sec, nsec} stamp.
                stamp = body.get("timestamp") or next(
                    (body[k][0]["timestamp"] for k in ("transforms", "entities", "deletions")
                     if body.get(k)),
                    None,
                )
                if stamp is None:
                    errors.append(f"{topic}: foxglove message without a timestamp")
                elif message.log_time != stamp["sec"] * 1_000_000_000 + stamp["nsec"]:
                    errors.append(f"{topic}: log_time {message.log_time} != timestamp {stamp}")
            elif "frame" not in body or "time_s" not in body:
                errors.append(f"{topic}: message without frame/time_s")
            elif abs(message.log_time - round(body["time_s"] * 1e9)) > 1:
                errors.append(f"{topic}: log_time {message.log_time} != time_s {body['time_s']}")
        if summary is not None and summary.statistics is not None:
            total = sum(want[t]["count"] for t in want)
            if summary.statistics.message_count != total:
                errors.append(f"summary says {summary.statistics.message_count} messages, expected {total}")
    for topic, w in want.items():
        got = channels.get(topic)
        if got is None:
            errors.append(f"missing topic {topic}")
            continue
        if got != (w["schema_name"], w["schema_encoding"], w["message_encoding"]):
            errors.append(f"{topic}: schema/encodings {got}, expected {w}")
        if counts[topic] != w["count"]:
            errors.append(f"{topic}: {counts[topic]} messages, expected {w['count']}")
    for topic in channels:
        if topic not in want:
            errors.append(f"unexpected topic {topic}")
    for e in errors:
        print("FAIL:", e)
    print(f"{path}: {len(channels)} topics, {sum(counts.values())} messages, "
          f"{'OK' if not errors else str(len(errors)) + ' problems'}")
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
