#!/usr/bin/env python3
"""An independent zenoh client (eclipse-zenoh from PyPI) in the cell: it confirms an action on
task/action (JSON wire format) and prints the sequencer's next prediction as one JSON line.

usage: prediction_client.py ENDPOINT CELL
"""
import json
import sys
import threading

import zenoh

endpoint, cell = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")
got = threading.Event()
result = {}


def on_sample(sample):
    result["encoding"] = str(sample.encoding)
    result["payload"] = json.loads(sample.payload.to_bytes())
    got.set()


with zenoh.open(conf) as session:
    sub = session.declare_subscriber(f"aip/{cell}/sequence/prediction", on_sample)
    action = {"stamp": 0.0, "step": 0, "label": "FP", "interaction": "plate", "predicted": None}
    for _ in range(20):
        session.put(f"aip/{cell}/task/action", json.dumps(action), encoding=zenoh.Encoding("application/json;aip.TaskAction/1"))
        if got.wait(0.5):
            break
    if not got.is_set():
        print("no prediction received", file=sys.stderr)
        sys.exit(1)
    print(json.dumps(result))
