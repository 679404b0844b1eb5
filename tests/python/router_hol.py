#!/usr/bin/env python3
"""One slow subscriber holds a zenoh router's forwarding from a publisher: measured, and the
router-side rule that stops it (zenoh 1.10, from PyPI: an independent client of our stack).

Four processes on loopback: a router; a publisher putting a 60 kB payload with blocking
congestion control (like `robot/status` or `robot/command`) and a small sample with dropping
congestion control (like `human/wrist`) every 10 ms; a fast subscriber of the small samples; a
"watcher" subscribing to the big ones whose session stops reading its link for HOLD seconds
(a stalled watcher on a slow link). Three cases:

  control     the watcher never stops reading
  held        it stops for HOLD s: once the socket buffers between router and watcher are full
              (up to net.ipv4.tcp_rmem's + tcp_wmem's maxima: 32 + 4 MB here, so HOLD is
              the time they take to fill plus 3.5 s, below zenoh's 5 s before it closes a
              link whose blocking put cannot go), the router's task that reads the
              publisher's link waits on the watcher's queue, so the publisher's puts wait and
              the fast subscriber's stream, another session on another key, stops too
              (eclipse-zenoh/zenoh#2585, #1876)
  rule        the same, with the router told to send everything to the watcher's zenoh id with
              dropping congestion control (`qos/network`, egress): the watcher loses samples,
              nobody else waits

usage: router_hol.py [--hold S] [--run S] [--port P] [--lease MS]
(prints the figures; exit 1 if a case does not behave as docs/deploy.md says)
"""
import argparse
import json
import multiprocessing as mp
import queue
import socket
import sys
import time

import zenoh

WATCHER_ID = "aaaa0001"
RATE = 60000 / 0.0105  # bytes/s of the big payloads, about 5.7 MB/s
RULE = [
    {
        "id": "watchers_never_hold_the_cell",
        "zids": [WATCHER_ID],
        "messages": ["put", "delete"],
        "flows": ["egress"],
        "overwrite": {"congestion_control": "drop"},
    }
]


def config(ep, mode, lease_ms, rule=False, zid=None):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    # a session that reads nothing sends no keep-alive either: with a lease shorter than the
    # hold the router ends the watcher's session, which then loses samples (the others are
    # held all the same: docs/deploy.md); 30 s outlives the hold
    c.insert_json5("transport/link/tx/lease", str(lease_ms))
    c.insert_json5("listen/endpoints" if mode == "router" else "connect/endpoints", json.dumps([ep]))
    if rule:
        c.insert_json5("qos/network", json.dumps(RULE))
    if zid:
        c.insert_json5("id", json.dumps(zid))
    return c


def router(ep, lease_ms, rule, stop):
    s = zenoh.open(config(ep, "router", lease_ms, rule=rule))
    stop.wait()
    s.close()


def publisher(ep, lease_ms, stop, out):
    s = zenoh.open(config(ep, "client", lease_ms))
    big = s.declare_publisher("hol/status", congestion_control=zenoh.CongestionControl.BLOCK)
    small = s.declare_publisher("hol/wrist", congestion_control=zenoh.CongestionControl.DROP)
    payload = b"x" * 60000
    longest, n = 0.0, 0
    while not stop.is_set():
        t = time.monotonic()
        big.put(payload)
        longest = max(longest, time.monotonic() - t)
        small.put(b"%d" % n)
        n += 1
        time.sleep(0.01)
    out.put(("publisher", longest, n))
    s.close()


def longest_gap(stamps):
    return max((b - a for a, b in zip(stamps, stamps[1:])), default=float("inf"))


def fast(ep, lease_ms, stop, out):
    s = zenoh.open(config(ep, "client", lease_ms))
    got = []
    s.declare_subscriber("hol/wrist", zenoh.handlers.Callback(lambda _: got.append(time.monotonic()), indirect=False))
    stop.wait()
    out.put(("fast", longest_gap(got), len(got)))
    s.close()


def watcher(ep, lease_ms, hold, stop, out):
    s = zenoh.open(config(ep, "client", lease_ms, zid=WATCHER_ID))
    got = []

    def on_sample(_):
        got.append(time.monotonic())
        if len(got) == 50 and hold > 0:
            time.sleep(hold)  # zenoh's reader of this session's link waits here

    # indirect=False: the callback runs on zenoh's reader, as a Rust callback does (the default
    # hands samples to a Python thread through an unbounded queue and never stops the reader)
    s.declare_subscriber("hol/status", zenoh.handlers.Callback(on_sample, indirect=False))
    stop.wait()
    out.put(("watcher", longest_gap(got), len(got)))
    s.close()


def socket_buffers():
    """The most a TCP connection's two ends buffer on loopback: the receiver's and the sender's
    autotuning maxima (the third figure of net.ipv4.tcp_rmem and tcp_wmem)."""
    total = 0
    for name in ["tcp_rmem", "tcp_wmem"]:
        with open(f"/proc/sys/net/ipv4/{name}") as f:
            total += int(f.read().split()[2])
    return total


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def case(port, lease_ms, hold, run, rule):
    ep = f"tcp/127.0.0.1:{port or free_port()}"
    stop, out = mp.Event(), mp.Queue()
    r = mp.Process(target=router, args=(ep, lease_ms, rule, stop))
    r.start()
    time.sleep(1.0)
    subs = [mp.Process(target=fast, args=(ep, lease_ms, stop, out)), mp.Process(target=watcher, args=(ep, lease_ms, hold, stop, out))]
    for p in subs:
        p.start()
    time.sleep(1.5)
    pub = mp.Process(target=publisher, args=(ep, lease_ms, stop, out))
    pub.start()
    time.sleep(run)
    stop.set()
    res = {}
    for _ in range(3):
        try:
            k, a, b = out.get(timeout=60)
        except queue.Empty:
            sys.exit(f"router_hol: no figures from {sorted({'publisher', 'fast', 'watcher'} - set(res))} within 60 s of the end (did the router open {ep}?)")
        res[k] = (a, b)
    for p in subs + [pub, r]:
        p.join(timeout=30)
        if p.is_alive():
            p.kill()
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hold", type=float, help="seconds the watcher stops reading (default: the socket buffers' fill time + 3.5 s)")
    ap.add_argument("--run", type=float, help="seconds the publisher publishes per case (default: HOLD + 8)")
    ap.add_argument("--port", type=int, default=0, help="the router's TCP port on 127.0.0.1 (default: one the kernel gives per case)")
    ap.add_argument("--lease", type=int, default=30000, help="every session's zenoh lease in ms (default 30000; the deploy configs': 3000)")
    a = ap.parse_args()
    if a.hold is None:
        buffers = socket_buffers()
        a.hold = buffers / RATE + 3.5
        print(f"socket buffers up to {buffers / 1e6:.1f} MB (tcp_rmem + tcp_wmem maxima): the watcher stops reading {a.hold:.1f} s")
    if a.run is None:
        a.run = a.hold + 8
    failed = []
    for name, hold, rule in [("control", 0.0, False), ("held", a.hold, False), ("rule", a.hold, True)]:
        res = case(a.port, a.lease, hold, a.run, rule)
        put_ms, puts = res["publisher"][0] * 1000, res["publisher"][1]
        gap_ms, fast_n = res["fast"][0] * 1000, res["fast"][1]
        wgap_ms, watcher_n = res["watcher"][0] * 1000, res["watcher"][1]
        print(
            f"{name:8} watcher stops reading {hold:4.1f} s: publisher's longest blocking put {put_ms:6.0f} ms "
            f"({puts} puts); fast subscriber's longest gap {gap_ms:6.0f} ms ({fast_n} samples); "
            f"watcher got {watcher_n} of {puts}, longest gap {wgap_ms:.0f} ms"
        )
        others_held = max(put_ms, gap_ms)
        if name == "held":
            if others_held < 1000:
                failed.append(f"held: nobody else was held ({others_held:.0f} ms): zenoh no longer blocks the router on a slow subscriber, update docs/deploy.md")
        elif others_held > 500:
            failed.append(f"{name}: the publisher or the fast subscriber was held {others_held:.0f} ms")
        if name == "rule" and watcher_n >= puts:
            failed.append("rule: the watcher lost nothing, so the router did not drop towards it: was the rule applied?")
        if name != "rule" and watcher_n != puts:
            failed.append(f"{name}: blocking congestion control lost {puts - watcher_n} samples towards the watcher")
    for f in failed:
        print("FAILED:", f)
    print("router_hol: " + ("ok" if not failed else f"{len(failed)} failed"))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
