"""Child-process roles of the benchmarks: ``python procs.py <role> [options]``.

Servers print ``READY <json>`` when serving and stop when their stdin closes (the parent's
:class:`harness.Child` closes it), so no child outlives its benchmark. Clients print
``RESULT <json>`` and exit. Every loop is bounded by a count and a deadline.

roles:
  router   a bare Zenoh router                       --listen EP [--connect EP]
  serve    `wbik serve` itself, as users start it     --listen EP [-- SERVE FLAGS...]  (READY carries its pid: CPU and
  RSS of its process tree)
  wbik     N wbik services (one per namespace)       --listen EP | --connect EP [--mode client|peer] [--robots N]
  [--prefix P] [--log DIR] [--stream-rate HZ] [--busy-poll-us US]
  bare     a queryable answering fixed bytes         --listen EP | --connect EP [--reply-size B] [--handler
  channel|callback|direct] [--busy-poll-us US] [--delay-us US] [--handle]  (--delay-us: busy-loop that long before
  each answer; --handle: answer with the service's request path, no log, a SolveReply)
  client   one thread per key, one get at a time     --connect EP --keys K1,K2 [--n N] [--duration S] [--rate HZ]
  [--busy-wait-us US]
  streamer base commands in, setpoints/state out     --connect EP [--namespace NS] [--cmd-rate HZ] [--duration S]
  mix      latency series in interleaved blocks      --plan JSON (in-process solve / request path, gets, pipe)
  pipe     the stance solve served over stdin/stdout  [--busy-poll-us US] (started by mix)
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import threading
import time

import zenoh

from wbik.server.service import DEFAULT_BUSY_POLL_S

from wbik_client.client import DEFAULT_BUSY_WAIT_S


def _conf(args, default_mode: str) -> zenoh.Config:
    from wbik.server.zenoh_config import ZenohOptions

    mode = getattr(args, "mode", None) or default_mode
    return ZenohOptions(mode=mode, listen=list(args.listen or []), connect=list(args.connect or [])).to_config()


def _ready(**info) -> None:
    print("READY " + json.dumps(info), flush=True)


def _wait_for_parent() -> None:
    """Block until the parent closes our stdin (or dies)."""
    try:
        sys.stdin.read()
    except Exception:
        pass


def role_router(args) -> int:
    session = zenoh.open(_conf(args, "router"))
    _ready(pid=_pid())
    _wait_for_parent()
    session.close()
    return 0


def _pid() -> int:
    import os

    return os.getpid()


def role_serve(args) -> int:
    """``wbik serve --listen EP FLAGS...`` (its supervisor, log writer, solve and stream workers),
    ready once it prints that it serves; stopped with SIGINT (Ctrl-C) when our stdin closes."""
    import signal

    extra = args.serve_args[1:] if args.serve_args[:1] == ["--"] else args.serve_args
    cmd = [sys.executable, "-m", "wbik_client.cli", "serve", "--listen", args.listen[0], *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if line.startswith("wbik: serving"):
            break
    else:
        print("".join(seen[-30:]), file=sys.stderr, flush=True)
        return 1
    threading.Thread(target=lambda: [seen.append(ln) for ln in proc.stdout], daemon=True).start()
    _ready(pid=proc.pid, keys=[line.split()[2]], log=line.rsplit(" log ", 1)[-1].strip())
    _wait_for_parent()
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        code = proc.wait()
    if code != 0:
        print("".join(seen[-30:]), file=sys.stderr, flush=True)
    print("RESULT " + json.dumps({"exit": code, "output": seen[-5:]}), flush=True)
    return 0


def role_wbik(args) -> int:
    from wbik.server.app import AppOptions, ServiceApp
    from wbik.server.zenoh_config import ZenohOptions

    mode = args.mode or ("client" if args.connect else "router")
    session = zenoh.open(_conf(args, mode))
    names = (
        [args.prefix]
        if args.robots == 1 and args.prefix == "go1"
        else [f"{args.prefix}-{i:03d}" for i in range(args.robots)]
    )
    stream = None
    if args.stream_rate:
        from wbik.server.stream import StreamOptions

        stream = StreamOptions(rate=args.stream_rate)
    apps = []
    for ns in names:
        log_path = f"{args.log}/{ns}.mcap" if args.log else None
        # the log in a process of its own as wbik serve; a fleet process: threads
        log_process = False if args.log_in_process else (True if args.robots == 1 else None)
        options = AppOptions(robot="go1", namespace=ns, zenoh=ZenohOptions(mode=mode), log_dir=None, log_path=log_path,
                             stream=stream, log_visuals=not args.no_visuals, busy_poll_s=args.busy_poll_us * 1e-6,
                             log_process=log_process)
        apps.append(ServiceApp(options, session=session))
    _ready(pid=_pid(), keys=[a.service.key_solve for a in apps])
    _wait_for_parent()
    stats = {a.service.key_solve: {"requests": a.service.stats.requests, "replies": a.service.stats.replies,
                                   "errors": a.service.stats.errors,
                                   "log_dropped": a.mcap.stats.dropped if a.mcap else 0,
                                   "ticks": a.stream.ticks if a.stream else 0,
                                   "missed": a.stream.missed if a.stream else 0} for a in apps}
    for a in apps:
        a.close()
    session.close()
    print("RESULT " + json.dumps(stats), flush=True)
    return 0


_STAMPS = struct.Struct("<qq")  # bare --stamps: the reply's attachment


def role_bare(args) -> int:
    session = zenoh.open(_conf(args, "client" if args.connect else "router"))
    key = args.key
    answer = bytes(args.reply_size)

    def answer_of(query) -> bytes:
        if args.delay_us:  # work as long as a solve first (a busy loop, holding the GIL as a solve does)
            t_end = time.perf_counter() + args.delay_us * 1e-6
            while time.perf_counter() < t_end:
                pass
        return answer

    if args.handle:  # the service's request path (no log) instead of fixed bytes
        from wbik.core import load_robot
        from wbik.server.service import SolveHandler

        handle = SolveHandler(load_robot("go1")).handle

        def answer_of(query) -> bytes:
            return handle(query.payload.to_bytes() if query.payload is not None else b"", time.time_ns())[1]

    def on_query(query) -> None:
        if not args.stamps:
            query.reply(key, answer_of(query))
            return
        # when the query reached Python and when its answer was ready (CLOCK_MONOTONIC, as the
        # client's perf_counter: the two ends' clocks are the same clock on one Linux machine)
        t_in = time.perf_counter_ns()
        out = answer_of(query)
        query.reply(key, out, attachment=_STAMPS.pack(t_in, time.perf_counter_ns()))

    if args.handler == "channel":
        from wbik_client.protocol import receive

        queryable = session.declare_queryable(key)
        channel, window = queryable.handler, max(0.0, args.busy_poll_us) * 1e-6

        def serve() -> None:
            while True:
                try:
                    q = receive(channel, window)
                except Exception:
                    return
                with q:
                    on_query(q)

        threading.Thread(target=serve, daemon=True).start()
    else:
        queryable = session.declare_queryable(key,
                                              zenoh.handlers.Callback(on_query, indirect=args.handler == "callback"))
    _ready(pid=_pid(), keys=[key])
    _wait_for_parent()
    queryable.undeclare()
    session.close()
    return 0


def role_client(args) -> int:
    from harness import stance_request

    from wbik.v1 import solve_pb2

    from wbik_client.protocol import receive

    wait_s = max(0.0, args.busy_wait_us) * 1e-6  # poll for each reply this long before sleeping (0: block at once)
    session = zenoh.open(_conf(args, "client"))
    keys = [k for k in args.keys.split(",") if k]
    req = stance_request(request_id="warm")
    results: dict[str, dict] = {}
    t_end = max(time.monotonic(), args.start_at) + args.duration + (30 if args.start_at else 0)

    def drive(key: str, slot: int) -> None:
        lat, done, solve_us, missed, errors = [], [], [], 0, 0
        period = 1.0 / args.rate if args.rate > 0 else 0.0
        r = type(req)()
        r.CopyFrom(req)
        reply = solve_pb2.SolveReply()
        # wait for the key to answer before timing anything
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if any(rep.ok is not None for rep in session.get(key, payload=r.SerializeToString(), timeout=2.0)):
                break
            time.sleep(0.05)
        for _ in range(args.warmup):
            for _ in session.get(key, payload=r.SerializeToString(), timeout=2.0):
                break
        if args.start_at:  # a common start for several client processes (CLOCK_MONOTONIC is system-wide)
            time.sleep(max(0.0, args.start_at - time.monotonic()))
        start = time.monotonic() + (slot * period / max(1, len(keys)))  # spread the robots over the period
        stop_at = min(t_end, start + args.duration) if args.start_at else t_end
        tick = 0
        for i in range(args.n):
            if time.monotonic() > stop_at:
                break
            if period:
                due = start + tick * period
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                elif now > due + period:  # a whole period late: count the ticks lost and re-anchor
                    lost = int((now - due) / period)
                    missed += lost
                    tick += lost
                tick += 1
            r.request_id = f"{slot}-{i}"
            r.client_stamp.FromNanoseconds(time.time_ns())
            payload = r.SerializeToString()
            t0 = time.perf_counter_ns()
            got = False
            data = b""
            try:
                rep = receive(session.get(key, payload=payload, timeout=2.0), wait_s)
            except zenoh.ZError:
                rep = None
            if rep is not None and rep.ok is not None:
                data = rep.ok.payload.to_bytes()
                got = True
            t1 = time.perf_counter_ns()
            if got:
                lat.append(t1 - t0)
                done.append(time.monotonic_ns())
                if args.parse:  # the service's own solve time, from the reply (outside the timing)
                    reply.ParseFromString(data)
                    solve_us.append(reply.solve_time_us)
            else:
                errors += 1
        results[key] = {"lat_ns": lat, "done_ns": done, "solve_us": solve_us, "missed": missed,
                        "errors": errors, "ticks": tick if period else len(lat) + errors}

    threads = [threading.Thread(target=drive, args=(k, i), daemon=True) for i, k in enumerate(keys)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(args.duration + 60)
    wall = time.monotonic() - t0
    session.close()
    print("RESULT " + json.dumps({"per_key": results, "wall_s": wall}), flush=True)
    return 0


def role_mix(args) -> int:
    """Several latency series measured in interleaved blocks, so that drift of a shared machine
    (this VM's speed moves by up to 2× over minutes) falls on every series alike.

    ``--plan`` is a JSON object: ``{"series": [...], "n": N, "block": B, "duration": S, "seed": K,
    "rate": HZ}`` (``rate``, optional: one sample per 1/HZ s instead of back to back);
    a series is ``{"name", "kind": "solve" | "handle" | "get", "connect": EP, "key": K,
    "wait_us": W, "parse": bool, "stamps": bool}``: ``solve`` is the core's solve of the stance problem in this
    process, ``handle`` the service's request path in this process (no transport, no log), ``get``
    a Zenoh get waited for with a ``wait_us`` busy-poll (0: block at once). A ``solve`` with a
    ``connect`` and ``key`` first makes an untimed get there, so the timed solve starts with the
    caches a network round has left, as a solve inside a service does. A ``get`` with ``stamps``
    (a ``bare --stamps`` server) also records its legs: to the server's Python, in it, and back.
    Each round runs one block of every series, in a fresh random order.
    """
    import numpy as np
    from harness import stance_request

    from wbik.core import load_robot, solve as solve_problem
    from wbik.server import codec
    from wbik.server.service import SolveHandler
    from wbik.server.zenoh_config import ZenohOptions
    from wbik.v1 import solve_pb2

    from wbik_client.protocol import receive

    plan = json.loads(args.plan)
    series = plan["series"]
    robot = load_robot("go1")
    req = stance_request(request_id="mix")
    problem, _ = codec.request_to_problem(robot, req)
    def solve(p):  # as the service solves it (a solver kept for the problem's layout)
        return solve_problem(robot, p)

    handler = SolveHandler(robot)
    sessions = {}
    for s in series:
        if s.get("connect") and s["connect"] not in sessions:
            sessions[s["connect"]] = zenoh.open(ZenohOptions(mode="client", connect=[s["connect"]]).to_config())
    reply = solve_pb2.SolveReply()
    pipes, pipe_children = {}, []
    for s in series:
        if s["kind"] == "pipe":  # a child process answering one byte per request over pipes
            child = subprocess.Popen([sys.executable, __file__, "pipe", "--busy-poll-us",
                                      str(s.get("server_poll_us", 0))], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
            pipe_children.append(child)
            w, r = child.stdin.fileno(), child.stdout.fileno()
            os.set_blocking(r, False)
            _read_byte(r, 0.0, timeout=60.0)  # its ready byte
            pipes[s["name"]] = (w, r)

    def once(s, payload: bytes):
        """One sample (ns) of series s, and the reply bytes for a get (b"" when none came)."""
        kind = s["kind"]
        if kind == "solve":
            if s.get("connect"):  # a network round first, untimed: the solve starts as it does in a service
                rep = fetch(s, payload)
                if rep is None or rep.ok is None:
                    return 0, b""  # counted as an error of the series
            t0 = time.perf_counter_ns()
            solve(problem)
            return time.perf_counter_ns() - t0, None
        if kind == "handle":
            t0 = time.perf_counter_ns()
            handler.handle(payload, time.time_ns())
            return time.perf_counter_ns() - t0, None
        if kind == "pipe":
            w, r = pipes[s["name"]]
            t0 = time.perf_counter_ns()
            os.write(w, b"s" if s.get("solve") else b"0")
            _read_byte(r, s.get("wait_us", 0) * 1e-6)
            return time.perf_counter_ns() - t0, None
        t0 = time.perf_counter_ns()
        rep = fetch(s, payload)
        t1 = time.perf_counter_ns()
        if rep is None or rep.ok is None:
            return t1 - t0, b""
        if s.get("stamps") and rep.ok.attachment is not None:
            t_in, t_out = _STAMPS.unpack(rep.ok.attachment.to_bytes())
            legs.append((s["name"], (t_in - t0) / 1000, (t_out - t_in) / 1000, (t1 - t_out) / 1000))
        return t1 - t0, rep.ok.payload.to_bytes()

    def fetch(s, payload: bytes):
        """One Zenoh get of series s: its first reply, or None."""
        try:
            return receive(sessions[s["connect"]].get(s["key"], payload=payload, timeout=2.0),
                           s.get("wait_us", 0) * 1e-6)
        except zenoh.ZError:
            return None

    out = {s["name"]: {"lat_us": [], "solve_us": [], "cpu_us": [], "legs_us": [], "errors": 0} for s in series}
    legs: list = []  # (series, to the server, in the server, back), from a server's stamps
    for s in series:  # every key answers before anything is timed
        deadline = time.monotonic() + 20
        while s["kind"] == "get" and time.monotonic() < deadline:
            if once(s, req.SerializeToString())[1]:
                break
            time.sleep(0.05)
        for _ in range(plan.get("warmup", 50)):
            once(s, req.SerializeToString())
    rng = np.random.default_rng(plan.get("seed", 1))
    block, n = int(plan["block"]), int(plan["n"])
    t_end = time.monotonic() + float(plan["duration"])
    period = 1.0 / plan["rate"] if plan.get("rate") else 0.0  # paced: one sample per period (a background probe)
    next_at = time.monotonic()
    i = 0
    while time.monotonic() < t_end and min(len(o["lat_us"]) + o["errors"] for o in out.values()) < n:
        for k in rng.permutation(len(series)):
            s = series[k]
            o = out[s["name"]]
            for _ in range(block):
                if period:
                    next_at += period
                    time.sleep(max(0.0, next_at - time.monotonic()))
                i += 1
                req.request_id = f"mix-{i}"
                req.client_stamp.FromNanoseconds(time.time_ns())
                legs.clear()
                dt, data = once(s, req.SerializeToString())
                if legs:
                    o["legs_us"].append(legs[0][1:])
                if data is None or data:
                    o["lat_us"].append(dt / 1000)
                    if data and s.get("parse"):  # the service's own solve time (outside the timing)
                        reply.ParseFromString(data)
                        o["solve_us"].append(reply.solve_time_us)
                        o["cpu_us"].append(reply.solve_cpu_us)
                else:
                    o["errors"] += 1
    for session in sessions.values():
        session.close()
    for child in pipe_children:
        child.stdin.close()
        child.wait(10)
    print("RESULT " + json.dumps({"series": out}), flush=True)
    return 0


def _read_byte(fd: int, window_s: float, timeout: float | None = None) -> bytes:
    """One byte from a non-blocking pipe: polled for ``window_s``, then waited for with select."""
    import select

    t_end = time.perf_counter() + window_s
    while True:
        try:
            data = os.read(fd, 1)
            if data:
                return data
            raise EOFError("the pipe closed")
        except BlockingIOError:
            pass
        if time.perf_counter() < t_end:
            os.sched_yield()
        elif not select.select([fd], [], [], timeout)[0]:
            raise TimeoutError("no byte on the pipe")


def role_pipe(args) -> int:
    """The stance solve served over stdin/stdout, one byte each way: ``s`` solves, ``0`` answers at
    once. With no Zenoh and no codec at all, it shows what a cross-process request/response costs
    on this machine by itself (the ``pipe`` series of ``mix``)."""
    from harness import stance_request

    from wbik.core import load_robot, solve
    from wbik.server import codec

    robot = load_robot("go1")
    problem, _ = codec.request_to_problem(robot, stance_request())
    r, w = sys.stdin.fileno(), sys.stdout.fileno()
    os.set_blocking(r, False)
    window = max(0.0, args.busy_poll_us) * 1e-6
    os.write(w, b"R")
    while True:
        try:
            op = _read_byte(r, window)
        except EOFError:
            return 0
        if op == b"s":
            solve(robot, problem)
        os.write(w, b"r")


def role_streamer(args) -> int:
    """Drive one streaming service: base commands at ``--cmd-rate``; measure what comes back.

    Command-to-setpoint latency: from publishing BaseCommand #s to receiving the first RobotState
    whose command_sequence is s (its JointSetpoints went out just before it, in the same tick).
    """
    from wbik.v1 import stream_pb2

    from wbik_client import protocol as keyexprs

    session = zenoh.open(_conf(args, "client"))
    ns = args.namespace
    sent: dict[int, int] = {}
    latency_ns: list[int] = []
    compute_s: list[float] = []
    arrivals: list[int] = []
    seen = {"seq": 0, "last": None, "joints": 0}
    lock = threading.Lock()

    def on_state(sample) -> None:
        now = time.perf_counter_ns()
        m = stream_pb2.RobotState()
        m.ParseFromString(sample.payload.to_bytes())
        with lock:
            seen["last"] = (m.timing.missed_total, m.timing.ticks_total)
            if measuring.is_set():
                compute_s.append(m.timing.compute)
            s = m.command_sequence
            if s > seen["seq"] and s in sent:
                seen["seq"] = s
                latency_ns.append(now - sent[s])

    def on_joints(sample) -> None:
        now = time.perf_counter_ns()
        if measuring.is_set():
            with lock:
                arrivals.append(now)

    measuring = threading.Event()
    subs = [session.declare_subscriber(keyexprs.state(ns), on_state),
            session.declare_subscriber(keyexprs.joints(ns), on_joints)]
    pub = session.declare_publisher(keyexprs.cmd_base(ns))
    deadline = time.monotonic() + 20
    while seen["last"] is None and time.monotonic() < deadline:  # the loop is running
        time.sleep(0.05)
    period = 1.0 / args.cmd_rate
    seq = 0
    start = time.monotonic()
    warm_until = start + args.warmup_s
    end = warm_until + args.duration
    first = None
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= warm_until and not measuring.is_set():
            with lock:
                first = seen["last"]
            measuring.set()
        seq += 1
        m = stream_pb2.BaseCommand(sequence=seq, vx=args.vx, gait="trot")
        m.client_stamp.FromNanoseconds(time.time_ns())
        data = m.SerializeToString()
        with lock:
            sent[seq] = time.perf_counter_ns()
        pub.put(data)
        due = start + seq * period
        left = due - time.monotonic()
        if left > 0:
            time.sleep(left)
    time.sleep(0.2)
    measuring.clear()
    with lock:
        last = seen["last"]
        lat, comp, arr = list(latency_ns), list(compute_s), list(arrivals)
    for s in subs:
        s.undeclare()
    pub.undeclare()
    session.close()
    gaps = [b - a for a, b in zip(arr, arr[1:])]
    missed = (last[0] - first[0]) if first and last else None
    ticks = (last[1] - first[1]) if first and last else None
    print("RESULT " + json.dumps({"latency_ns": lat, "compute_s": comp, "gaps_ns": gaps,
                                  "missed": missed, "ticks": ticks, "commands": seq}), flush=True)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="procs")
    sub = p.add_subparsers(dest="role", required=True)
    for name in ("router", "serve", "wbik", "bare", "client", "streamer", "mix", "pipe"):
        s = sub.add_parser(name)
        s.add_argument("--listen", action="append", default=[])
        s.add_argument("--connect", action="append", default=[])
        s.add_argument("--mode", choices=["router", "peer", "client"])
    sub.choices["serve"].add_argument("serve_args", nargs=argparse.REMAINDER, help="flags for wbik serve (after --)")
    sub.choices["wbik"].add_argument("--robots", type=int, default=1)
    sub.choices["wbik"].add_argument("--prefix", default="go1")
    sub.choices["wbik"].add_argument("--log", default=None)
    sub.choices["wbik"].add_argument("--stream-rate", type=float, default=0.0)
    sub.choices["wbik"].add_argument("--log-in-process", action="store_true",
                                     help="the MCAP writer on a thread of the service's process "
                                          "(default: a writer process)")
    sub.choices["wbik"].add_argument("--no-visuals", action="store_true",
                                     help="log requests and replies only, no Foxglove channels")
    sub.choices["wbik"].add_argument("--busy-poll-us", type=float, default=DEFAULT_BUSY_POLL_S * 1e6,
                                     help="the service's busy-poll window (default: the service's default)")
    st = sub.choices["streamer"]
    st.add_argument("--namespace", default="go1")
    st.add_argument("--cmd-rate", type=float, default=50.0)
    st.add_argument("--vx", type=float, default=0.3)
    st.add_argument("--duration", type=float, default=60.0)
    st.add_argument("--warmup-s", type=float, default=2.0)
    sub.choices["bare"].add_argument("--key", default="bench/bare")
    sub.choices["bare"].add_argument("--reply-size", type=int, default=488)
    sub.choices["bare"].add_argument("--delay-us", type=float, default=0.0,
                                     help="busy-loop this long before each answer (a stand-in for a solve)")
    sub.choices["bare"].add_argument("--stamps", action="store_true",
                                     help="attach when each query reached Python and when its answer was ready")
    sub.choices["bare"].add_argument("--handle", action="store_true",
                                     help="answer with the service's request path (SolveHandler, no log)")
    sub.choices["bare"].add_argument("--handler", choices=["channel", "callback", "direct"], default="channel")
    sub.choices["bare"].add_argument("--busy-poll-us", type=float, default=DEFAULT_BUSY_POLL_S * 1e6,
                                     help="channel handler: poll this long for the next query before "
                                          "sleeping, as the service does")
    c = sub.choices["client"]
    c.add_argument("--keys", required=True)
    c.add_argument("--n", type=int, default=1000)
    c.add_argument("--duration", type=float, default=30.0)
    c.add_argument("--rate", type=float, default=0.0)
    c.add_argument("--warmup", type=int, default=50)
    c.add_argument("--busy-wait-us", type=float, default=0.0,
                   help="poll for each reply this long before sleeping (WbikClient polls "
                        f"{DEFAULT_BUSY_WAIT_S * 1e6:.0f}; default 0: block at once, as Zenoh does)")
    c.add_argument("--parse", action="store_true", help="parse each SolveReply and record its solve_time_us")
    c.add_argument("--start-at", type=float, default=0.0, help="time.monotonic() at which to start the measured loop")
    sub.choices["mix"].add_argument("--plan", required=True, help="JSON: the series, n, block, duration (see role_mix)")
    sub.choices["pipe"].add_argument("--busy-poll-us", type=float, default=0.0)
    args = p.parse_args(argv)
    roles = {"router": role_router, "serve": role_serve, "wbik": role_wbik, "bare": role_bare,
             "client": role_client, "streamer": role_streamer, "mix": role_mix, "pipe": role_pipe}
    return roles[args.role](args)


if __name__ == "__main__":
    sys.exit(main())
