#!/usr/bin/env python3
"""An independent zenoh client (eclipse-zenoh from PyPI) outside the cell: it connects to the
endpoint that `aip cell -l` opened and prints every task/handover as one JSON line
{"encoding": ..., "payload": ...} (the cell runs with --wire json, so the payload is plain JSON).

usage: handover_listener.py ENDPOINT CELL COUNT TIMEOUT_S
"""
import json
import sys
import threading

import zenoh

endpoint, cell, count, timeout = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")
done = threading.Event()
seen = []


def on_sample(sample):
    seen.append({"encoding": str(sample.encoding), "payload": json.loads(sample.payload.to_bytes())})
    print(json.dumps(seen[-1]), flush=True)
    if len(seen) >= count:
        done.set()


with zenoh.open(conf) as session:
    sub = session.declare_subscriber(f"aip/{cell}/task/handover", on_sample)
    print(json.dumps({"ready": True}), flush=True)
    done.wait(timeout)
sys.exit(0 if len(seen) >= count else 1)
