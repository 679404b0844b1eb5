#!/usr/bin/env python3
"""The cell in docker compose, tested across hosts: each service is a container with its own
address on the project network, and the test is an independent zenoh client (eclipse-zenoh from
PyPI) on the host, reading through the router's port published on the host's loopback.

Every link is TLS with mutual authentication, and the router's access control lets each service
put and read only its own keys (deploy/zenoh/router.json5); the `certs` service makes the
certificates into a folder of the host on `up`.

One full assembly (user 19, 17 handovers), during which:
  1. every container is healthy, and the host sees task/handover (also through `aip watch` and
     the PyPI zenoh CLI `zenoh subscribe`, with the operator's certificate);
  1b. security: a client without a certificate cannot connect; one with the sequencer's
     certificate cannot command the robot (the arm never sees it), nor can the recorder's or the
     operator's publish anything; the executive's certificate can (on a probe cell);
  1c. the recorder is stopped for a handover and started again: its new file recovers the
     handover it missed from the executive's cache;
  2. the sequencer's container is stopped: the executive goes reactive (steps not pre-triggered)
     and no step is lost; it is started again: anticipation resumes;
  3. the sequencer is cut off the network (docker network disconnect): the same, and it rejoins;
  4. the router is restarted: every service reconnects by itself and the assembly finishes;
  5. after `docker compose down` the recorder's MCAP on the host is complete (the PyPI mcap
     package reads it, summary included) and holds all 17 handovers, also those published
     while the router was restarting;
  6. then the sequencer on another host (deploy/README.md's recipe): the cell without its
     sequencer, and `aip-sequencer --tls DIR -e quic/HOST:PORT` with a certificate of its own
     (`aip certs --ca`) in a network namespace with its own address
     (ip netns + veth), reaching the cell only through the router's published port: it is seen,
     and the cell anticipates with it.
Everything is torn down at the end, on failure too (the services' logs are printed then).

usage: compose_test.py [--aip target/debug/aip] [--image aip:latest] [--time-scale 4]
"""
import argparse
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time

import zenoh
import zenoh.ext
from mcap.reader import make_reader

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", ".."))
SERVICES = ["sequencer", "primitives", "recorder", "arm-sim"]
STEPS = 17


def log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def compose_command():
    """`docker compose` (v2) when the plugin is there, else `docker-compose` (v1)."""
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    sys.exit("neither `docker compose` nor `docker-compose` is installed")


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)
    log(f"ok: {what}")


class Cell:
    """One compose project of the top-level docker-compose.yml."""

    def __init__(self, project, env):
        self.project = project
        self.env = dict(os.environ, **env)
        self.base = compose_command() + ["-f", os.path.join(ROOT, "docker-compose.yml"), "-p", project]

    def compose(self, *args, timeout=180):
        r = subprocess.run(self.base + list(args), env=self.env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        if r.returncode != 0:
            raise Failure(f"compose {' '.join(args)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
        return r.stdout

    def container(self, service):
        cid = self.compose("ps", "-q", service).strip()
        if not cid:
            raise Failure(f"no container for {service}")
        return cid

    def health(self, service):
        r = subprocess.run(["docker", "inspect", "-f", "{{.State.Health.Status}}", self.container(service)], capture_output=True, text=True)
        return r.stdout.strip()

    def network(self):
        return f"{self.project}_cell"

    def logs(self, service=None):
        args = ["logs", "--no-color"] + ([service] if service else [])
        try:
            return self.compose(*args, timeout=60)
        except Failure as e:
            return str(e)


def tls_settings(certs, name):
    """The zenoh config keys (and JSON5 values) of mutual TLS with the certificate `name` from the
    folder `certs` (none: only the CA, to check the router's certificate)."""
    out = [("transport/link/tls/root_ca_certificate", json.dumps(os.path.join(certs, "ca.pem")))]
    if name is not None:
        out += [("transport/link/tls/connect_certificate", json.dumps(os.path.join(certs, f"{name}.pem"))),
                ("transport/link/tls/connect_private_key", json.dumps(os.path.join(certs, f"{name}-key.pem"))),
                ("transport/link/tls/enable_mtls", "true")]
    return out


def client_config(endpoint, certs=None, name="operator", connect_once=False):
    """deploy/zenoh/client.json5 pointed at `endpoint`, with the certificate `name` from the
    folder `certs` (none: no client certificate at all, only the CA to check the router's)."""
    conf = zenoh.Config.from_file(os.path.join(ROOT, "deploy", "zenoh", "client.json5"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if certs is not None:
        for k, v in tls_settings(certs, name):
            conf.insert_json5(k, v)
    if connect_once:
        conf.insert_json5("connect/timeout_ms", "3000")
        conf.insert_json5("connect/exit_on_failure", "true")
    return conf


class Watcher:
    """The host's view: handovers, cell events and the services' liveliness tokens."""

    def __init__(self, endpoint, cell, certs):
        conf = client_config(endpoint, certs)
        self.lock = threading.Condition()
        self.handovers = {}  # step -> payload (the last one seen)
        self.handover_count = 0
        self.events = []
        self.alive = set()
        self.session = zenoh.open(conf)
        self.subs = [
            # with the executive's cache of past handovers (task/handover is durable): on a
            # loaded machine the cell had handed over step 0 before the host could subscribe
            # (KeyError: 0 at "step 0 is pre-triggered", with clippy running beside the test)
            zenoh.ext.declare_advanced_subscriber(
                self.session,
                f"aip/{cell}/task/handover",
                self._handover,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
            ),
            self.session.declare_subscriber(f"aip/{cell}/sim/event", self._event),
            self.session.liveliness().declare_subscriber(f"aip/{cell}/alive/**", self._token, history=True),
        ]

    def _handover(self, s):
        h = json.loads(s.payload.to_bytes())
        with self.lock:
            self.handovers[h["step"]] = h
            self.handover_count += 1
            self.lock.notify_all()

    def _event(self, s):
        e = json.loads(s.payload.to_bytes())
        with self.lock:
            self.events.append(e)
            self.lock.notify_all()

    def _token(self, s):
        name = str(s.key_expr).rsplit("/", 1)[-1]
        with self.lock:
            if s.kind == zenoh.SampleKind.PUT:
                self.alive.add(name)
            else:
                self.alive.discard(name)
            self.lock.notify_all()

    def wait(self, pred, timeout, what):
        t0 = time.time()
        with self.lock:
            while not pred():
                left = timeout - (time.time() - t0)
                if left <= 0:
                    raise Failure(f"timed out after {timeout:.0f} s waiting for {what}")
                self.lock.wait(min(left, 0.5))
        log(f"ok: {what} ({time.time() - t0:.1f} s)")

    def last_step(self):
        with self.lock:
            return max(self.handovers, default=-1)

    def finished(self):
        return any("finished" in json.dumps(e["event"]) for e in self.events)

    def close(self):
        for s in self.subs:
            s.undeclare()
        self.session.close()


def cli_sees_handover(argv, timeout):
    """Runs a host CLI subscriber until it prints a handover line (or times out)."""
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    seen = []

    def read():
        for line in p.stdout:
            seen.append(line)
            if '"wait_s"' in line and '"pretriggered"' in line:
                return

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout)
    p.kill()
    p.wait()
    return any('"wait_s"' in l for l in seen), "".join(seen[-5:])


def steps_in_log(text, pattern):
    return [int(m.group(1)) for m in re.finditer(pattern, text)]


def close_quietly(watcher):
    if watcher is not None:
        try:
            watcher.close()
        except Exception:
            pass


def tear_down(cell):
    """`compose down -v`, whatever happened before."""
    try:
        cell.compose("down", "-v", "--remove-orphans", "-t", "5")
    except Exception as e:
        print(f"teardown: {e}", flush=True)


def security(cell, cell_id, endpoint, certs, watcher):
    """Who may connect and publish, through the router's published port (the host is another
    address than the containers): only what deploy/zenoh/router.json5 allows gets through."""
    try:
        s = zenoh.open(client_config(endpoint, certs, name=None, connect_once=True))
        s.close()
        raise Failure("a client without a certificate opened a session")
    except zenoh.ZError as e:
        log(f"ok: a client without a certificate is refused ({str(e)[:80]})")
    try:
        s = zenoh.open(client_config(f"tcp/{endpoint.split('/', 1)[1]}", connect_once=True))
        s.close()
        raise Failure("a plain TCP client opened a session")
    except zenoh.ZError:
        log("ok: plain TCP is refused")
    probe = "probe"
    seen = {"cmd": [], "other": []}
    lock = threading.Lock()

    def keep(kind):
        def f(s):
            with lock:
                seen[kind].append((str(s.key_expr), json.loads(s.payload.to_bytes())))
        return f

    subs = [
        watcher.session.declare_subscriber(f"aip/{probe}/robot/command", keep("cmd")),
        watcher.session.declare_subscriber(f"aip/{cell_id}/robot/status", keep("other")),
        watcher.session.declare_subscriber(f"aip/{probe}/task/**", keep("other")),
    ]
    time.sleep(1)
    # an empty trajectory: the arm would answer Rejected if it ever saw one
    cmd = lambda i: json.dumps({"id": i, "revision": 0, "purpose": "home", "step": 0, "part": "", "start": 0.0,
                                "trajectory": {"joints": [], "points": []}, "grasp": None})
    enc = "application/json;aip.RobotCommand/1"
    sessions = {n: zenoh.open(client_config(endpoint, certs, name=n)) for n in ["sequencer", "recorder", "operator", "primitives"]}
    try:
        for n in ["sequencer", "recorder", "operator"]:
            i = {"sequencer": 771001, "recorder": 771002, "operator": 771003}[n]
            sessions[n].put(f"aip/{cell_id}/robot/command", cmd(i), encoding=enc)
            sessions[n].put(f"aip/{probe}/robot/command", cmd(i), encoding=enc)
            sessions[n].put(f"aip/{probe}/task/handover", json.dumps({"step": 99}), encoding="application/json")
        sessions["primitives"].put(f"aip/{probe}/robot/command", cmd(771004), encoding=enc)
        t0 = time.time()
        while time.time() - t0 < 10:
            with lock:
                if seen["cmd"]:
                    break
            time.sleep(0.1)
        time.sleep(2)
    finally:
        for s in sessions.values():
            s.close()
        for s in subs:
            s.undeclare()
    ids = [m["id"] for _, m in seen["cmd"]]
    check(ids == [771004], f"only the executive's certificate puts robot/command (seen on the probe cell: {ids})")
    statuses = [m for _, m in seen["other"] if m.get("id", 0) // 1000 == 771]
    check(not statuses, f"the arm never answered the sequencer's, the recorder's or the operator's command: {statuses}")
    handovers = [k for k, _ in seen["other"] if k.endswith("task/handover")]
    check(not handovers, f"the recorder and the operator publish nothing: {handovers}")
    arm_log = cell.logs("arm-sim")
    check(all(str(i) not in arm_log for i in (771001, 771002, 771003)), "the arm-sim's log never mentions those commands")


def recordings(rec_dir, cell_id):
    """The recorder's files, in order (aip-CELL.mcap, then aip-CELL-1.mcap after a restart)."""
    first = os.path.join(rec_dir, f"aip-{cell_id}.mcap")
    more = sorted((p for p in os.listdir(rec_dir) if re.fullmatch(rf"aip-{cell_id}-\d+\.mcap", p)), key=lambda p: int(p.rsplit("-", 1)[1][:-5]))
    return [first] + [os.path.join(rec_dir, p) for p in more]


def recorded_steps(path, cell_id):
    with open(path, "rb") as f:
        return {json.loads(m.data)["step"] for _, _, m in make_reader(f).iter_messages(topics=[f"aip/{cell_id}/task/handover"])}


def run(args):
    cell_id = "dock"
    port = free_port()
    rec_dir = tempfile.mkdtemp(prefix="aip-compose-rec-")
    certs = tempfile.mkdtemp(prefix="aip-compose-certs-")
    project = f"aiptest{os.getpid()}"
    cell = Cell(project, {
        "AIP_IMAGE": args.image,
        "AIP_CELL": cell_id,
        "AIP_PORT": str(port),
        "AIP_RECORDINGS": rec_dir,
        "AIP_CERTS": certs,
        "AIP_WIRE": "json",
        "AIP_FIDELITY": "kinematic",
        "AIP_TIME_SCALE": str(args.time_scale),
        "AIP_SIM_USER": "19",
        "RUST_LOG": "info,zenoh=warn",
    })
    endpoint = f"quic/localhost:{port}"
    watcher = None
    ok = False
    t_start = time.time()
    try:
        log(f"compose up (project {project}, router on {endpoint}, recordings in {rec_dir})")
        cell.compose("up", "-d")
        t_up = time.time()
        # -- 1. healthy, and the host reads the cell
        deadline = time.time() + 120
        while True:
            states = {s: cell.health(s) for s in ["router"] + SERVICES}
            # the host watches from the router's first healthy moment: on a slow machine the
            # cell is assembling before every container reports healthy
            if watcher is None and states["router"] == "healthy":
                watcher = Watcher(endpoint, cell_id, certs)
            if all(v == "healthy" for v in states.values()):
                break
            if time.time() > deadline:
                raise Failure(f"not all containers healthy after 120 s: {states}")
            time.sleep(1)
        log(f"ok: all 5 containers healthy ({time.time() - t_up:.1f} s after up): {states}")
        check(all(os.path.exists(os.path.join(certs, f"{n}.pem")) for n in ["router"] + SERVICES + ["operator"]), f"the certs service made the certificates in {certs}")
        watcher.wait(lambda: set(SERVICES) <= watcher.alive, 30, "the host sees every service's token through the router's port")
        if args.aip:
            seen, tail = cli_sees_handover([args.aip, "watch", "-m", "client", "-e", endpoint, "--tls", certs, "--tls-name", "operator", f"aip/{cell_id}/task/handover"], 90)
            check(seen, f"`aip watch` on the host shows task/handover (last lines: {tail!r})")
        if shutil.which("zenoh"):
            cfg = [a for k, v in tls_settings(certs, "operator") for a in ("--cfg", f"{k}:{v}")]
            seen, tail = cli_sees_handover(["zenoh", "--mode", "client", "--connect", endpoint, *cfg, "subscribe", "-k", f"aip/{cell_id}/task/handover", "--decoder", "text"], 90)
            check(seen, f"`zenoh subscribe` (PyPI zenoh-cli) on the host shows task/handover (last lines: {tail!r})")
        elif os.environ.get("CI"):
            raise Failure("the zenoh CLI (PyPI zenoh-cli) is not installed")
        else:
            log("SKIPPED the zenoh CLI check: pip install zenoh-cli (CI installs it)")
        watcher.wait(lambda: watcher.last_step() >= 1, 120, "handovers 0 and 1")
        check(watcher.handovers[0]["pretriggered"], "with the sequencer up, step 0 is pre-triggered")
        # -- 1b. who may connect, command and publish
        security(cell, cell_id, endpoint, certs, watcher)
        # -- 1c. the recorder misses a handover, and recovers it when it is back
        cell.compose("stop", "recorder")
        before = watcher.handover_count
        watcher.wait(lambda: watcher.handover_count > before, 120, "a handover while the recorder is stopped")
        missed_step = watcher.last_step()
        cell.compose("start", "recorder")
        log(f"recorder stopped during step {missed_step}, started again")
        # one fault at a time: the recorder back and a handover after it, before the next one
        watcher.wait(lambda: "recorder" in watcher.alive, 60, "the restarted recorder's token")
        back = watcher.handover_count
        watcher.wait(lambda: watcher.handover_count > back, 120, "a handover with the restarted recorder")

        def outage(name, cut, heal):
            cut()
            watcher.wait(lambda: "sequencer" not in watcher.alive, 30, f"{name}: the sequencer's token is gone")
            gone = watcher.last_step()
            check(gone + 2 < STEPS, f"{name}: steps left to observe (sequencer gone after step {gone})")
            watcher.wait(lambda: watcher.last_step() >= gone + 2, 150, f"{name}: handovers up to step {gone + 2} without the sequencer")
            reactive = watcher.handovers[gone + 2]
            check(not reactive["pretriggered"], f"{name}: step {gone + 2} served reactively (not pre-triggered)")
            heal()
            watcher.wait(lambda: "sequencer" in watcher.alive, 60, f"{name}: the sequencer's token is back")
            back = watcher.last_step()
            check(back + 2 < STEPS, f"{name}: steps left to observe (sequencer back after step {back})")
            watcher.wait(lambda: watcher.last_step() >= back + 2, 150, f"{name}: handovers up to step {back + 2} with the sequencer back")
            check(any(watcher.handovers[s]["pretriggered"] for s in (back + 1, back + 2)), f"{name}: anticipation resumed (step {back + 1} or {back + 2} pre-triggered)")
            missing = [s for s in range(watcher.last_step() + 1) if s not in watcher.handovers]
            check(not missing, f"{name}: no step lost so far (steps 0..{watcher.last_step()} all handed over)")

        # -- 2. the sequencer's container stopped, then started
        outage("stop", lambda: cell.compose("stop", "sequencer"), lambda: cell.compose("start", "sequencer"))
        # -- 3. the sequencer cut off the network, then reconnected
        seq = cell.container("sequencer")
        net = cell.network()

        def disconnect():
            subprocess.run(["docker", "network", "disconnect", net, seq], check=True)

        def reconnect():
            subprocess.run(["docker", "network", "connect", net, seq], check=True)

        outage("network disconnect", disconnect, reconnect)
        # -- 4. the router restarted, right after a handover (the human is busy then)
        before = watcher.handover_count
        watcher.wait(lambda: watcher.handover_count > before, 120, "a handover, to restart the router after")
        restart_step = watcher.last_step()
        t0 = time.time()
        cell.compose("restart", "router")
        log(f"router restarted after step {restart_step} ({time.time() - t0:.1f} s)")
        watcher.wait(lambda: set(SERVICES) <= watcher.alive, 60, "every service reconnected to the restarted router (tokens back)")
        watcher.wait(watcher.finished, 300, "the assembly finished after the router restart")
        sim_log = cell.logs("arm-sim")
        delivered = steps_in_log(sim_log, r"part delivered step=(\d+)")
        check(sorted(delivered) == list(range(STEPS)), f"the arm-sim delivered every step once: {sorted(delivered)}")
        served = set(steps_in_log(cell.logs("primitives"), r"handover step=(\d+)"))
        check(served == set(range(STEPS)), f"the primitives service reported every step: {sorted(served)}")
        for s in ["router"] + SERVICES:
            state = subprocess.run(["docker", "inspect", "-f", "{{.RestartCount}} {{.State.Status}}", cell.container(s)], capture_output=True, text=True).stdout.split()
            check(state[1] == "running" and (state[0] == "0"), f"{s} ran the whole assembly in one process (restarts {state[0]}, {state[1]})")
        # -- 5. down; the recording is complete on the host
        watcher.close()
        watcher = None
        t0 = time.time()
        cell.compose("down")
        log(f"compose down ({time.time() - t0:.1f} s)")
        files = recordings(rec_dir, cell_id)
        check(len(files) == 2 and all(os.path.exists(p) for p in files), f"the recordings before and after the recorder's restart are on the host: {files}")
        first, second = recorded_steps(files[0], cell_id), recorded_steps(files[1], cell_id)
        check(missed_step in second, f"the restarted recorder recovered step {missed_step}, handed over while it was stopped, from the executive's cache (its file has {sorted(second)})")
        check(second == set(range(STEPS)), f"the recording holds all {STEPS} handovers, those around the router restart after step {restart_step} included (and those before the recorder started, from the cache): {sorted(second)}")
        check(first | second == set(range(STEPS)), f"the two recordings hold all {STEPS} handovers: {sorted(first | second)}")
        path = files[1]
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            check(summary is not None and summary.statistics is not None, "the MCAP has its summary and statistics (the file was finished)")
            topics = {c.topic for c in summary.channels.values()}
            for k in ["task/handover", "robot/command", "robot/status", "human/wrist", "sequence/prediction", "sim/event"]:
                check(f"aip/{cell_id}/{k}" in topics, f"the recording has aip/{cell_id}/{k}")
            check(summary.statistics.message_count > 10000, f"{summary.statistics.message_count} messages recorded")
        ok = True
        log(f"PASSED: the cell in docker compose ({time.time() - t_start:.0f} s)")
    finally:
        close_quietly(watcher)
        if not ok:
            full = os.path.join(tempfile.gettempdir(), f"{project}-logs.txt")
            with open(full, "w") as f:
                f.write(cell.logs())
            print(f"---- the services' logs (last 60 lines each; all of them in {full})", flush=True)
            for s in ["router"] + SERVICES:
                print("\n".join(cell.logs(s).splitlines()[-60:]), flush=True)
        tear_down(cell)
        shutil.rmtree(rec_dir, ignore_errors=True)
        shutil.rmtree(certs, ignore_errors=True)
    return ok


def sh(*argv):
    r = subprocess.run(list(argv), capture_output=True, text=True)
    if r.returncode != 0:
        raise Failure(f"{' '.join(argv)}: {r.stderr.strip()}")
    return r.stdout


def run_remote(args):
    """The sequencer on another host, as deploy/README.md tells: the cell without its sequencer,
    the router's port published on an address of the cell's host, and `aip-sequencer -c
    deploy/zenoh/client.json5 --tls DIR -e quic/HOST:PORT` on another host, with a certificate of
    its own (`aip certs --ca CELL-CERTS --out DIR --name sequencer`): a network namespace with its
    own address behind a veth pair (ip netns), reaching the cell only through that port."""
    if not args.aip:
        log("SKIPPED the remote-sequencer check: give --aip (the sequencer binary is taken beside it)")
        return True
    seq_bin = os.path.join(os.path.dirname(args.aip), "aip-sequencer")
    cell_id = "remote"
    port = free_port()
    pid = os.getpid()
    ns, vh, vn = f"aipns{pid}", f"aiph{pid % 100000}", f"aipn{pid % 100000}"
    net = f"10.213.{pid % 250}"
    host_ip, other_ip = f"{net}.1", f"{net}.2"
    tag = f"aipremote{pid}"
    rec_dir = tempfile.mkdtemp(prefix="aip-remote-rec-")
    certs = tempfile.mkdtemp(prefix="aip-remote-certs-")
    other_certs = os.path.join(certs, "other-host")
    cell = Cell(tag, {
        "AIP_CERTS": certs,
        # the router's certificate must name the address the other host connects to
        "AIP_CERT_HOSTS": host_ip,
        "AIP_IMAGE": args.image,
        "AIP_CELL": cell_id,
        "AIP_PORT": str(port),
        "AIP_BIND": host_ip,
        "AIP_RECORDINGS": rec_dir,
        "AIP_WIRE": "json",
        "AIP_FIDELITY": "kinematic",
        "AIP_TIME_SCALE": str(args.time_scale),
    })
    ok = False
    watcher = None
    seq = None
    seq_log = tempfile.TemporaryFile(mode="w+")
    try:
        try:
            sh("ip", "netns", "add", ns)
        except Failure as e:
            if os.environ.get("CI"):
                raise
            log(f"SKIPPED the remote-sequencer check: cannot make a network namespace ({e})")
            return True
        sh("ip", "link", "add", vh, "type", "veth", "peer", "name", vn)
        sh("ip", "link", "set", vn, "netns", ns)
        sh("ip", "addr", "add", f"{host_ip}/24", "dev", vh)
        sh("ip", "link", "set", vh, "up")
        for cmd in (["ip", "addr", "add", f"{other_ip}/24", "dev", vn], ["ip", "link", "set", vn, "up"], ["ip", "link", "set", "lo", "up"]):
            sh("ip", "netns", "exec", ns, *cmd)
        endpoint = f"quic/{host_ip}:{port}"
        log(f"the cell without its sequencer, its router on {endpoint}; the other host is {other_ip} (netns {ns})")
        cell.compose("up", "-d", "router", "primitives", "recorder", "arm-sim")
        watcher = Watcher(endpoint, cell_id, certs)
        watcher.wait(lambda: {"primitives", "arm-sim", "recorder"} <= watcher.alive, 90, "the cell is up without a sequencer")
        check("sequencer" not in watcher.alive, "no sequencer in the cell")
        # the other host's own certificate, signed by the cell's CA; it gets no CA key
        sh(args.aip, "certs", "--ca", certs, "--out", other_certs, "--name", "sequencer")
        check(not os.path.exists(os.path.join(other_certs, "ca-key.pem")), "the other host's folder holds no CA key")
        seq = subprocess.Popen(
            ["ip", "netns", "exec", ns, seq_bin, "-c", os.path.join(ROOT, "deploy", "zenoh", "client.json5"), "--tls", other_certs, "-e", endpoint, "--cell", cell_id],
            stdout=seq_log,
            stderr=seq_log,
        )
        watcher.wait(lambda: "sequencer" in watcher.alive, 60, f"the sequencer on {other_ip} is seen through {endpoint}")
        seen = watcher.last_step()
        watcher.wait(
            lambda: any(h["pretriggered"] for s, h in watcher.handovers.items() if s > seen + 1),
            150,
            "a handover pre-triggered with the remote sequencer's prediction",
        )
        check("the sequencer is up: anticipation on" in cell.logs("primitives"), "the primitives service anticipates with the remote sequencer")
        ok = True
        log("PASSED: the sequencer on another host")
    finally:
        close_quietly(watcher)
        if seq is not None:
            seq.terminate()
            try:
                seq.wait(10)
            except subprocess.TimeoutExpired:
                seq.kill()
        if not ok:
            seq_log.seek(0)
            print("---- the remote sequencer's log\n" + seq_log.read()[-3000:], flush=True)
            print("\n".join(cell.logs("primitives").splitlines()[-40:]), flush=True)
        tear_down(cell)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        subprocess.run(["ip", "link", "del", vh], capture_output=True)
        shutil.rmtree(rec_dir, ignore_errors=True)
        shutil.rmtree(certs, ignore_errors=True)
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--aip", help="the aip CLI on the host (for the `aip watch` check)")
    ap.add_argument("--image", default=os.environ.get("AIP_IMAGE", "aip:latest"))
    ap.add_argument("--time-scale", type=float, default=4.0)
    args = ap.parse_args()
    try:
        ok = run(args) and run_remote(args)
    except Failure as e:
        print(f"FAILED: {e}", flush=True)
        ok = False
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
