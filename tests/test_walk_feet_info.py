"""`wbik walk`, `wbik feet`, `wbik info` and `wbik solve`'s options as the README shows them, against
`wbik serve` in its own process (or, for the walk summary's arithmetic, a stream of RobotStates
published on a real router)."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import threading
import time

import pytest

from conftest import free_port
from helpers import USER_ENV, WBIK, readme_block_after, wait_until
from wbik.core import Configuration, load_robot
from wbik.server.mcaplog.reading import decoder_for, read_log
from wbik.v1 import stream_pb2

from wbik_client import protocol

SUMMARY = re.compile(r"wbik walk: (\d+) commands sent, (\d+) setpoints and (\d+) states received, the plan moved "
                     r"the base (\d+\.\d+) m "
                     r"and turned it (-?\d+)° \(open loop: no measurements, the plan only\), (\d+) missed ticks")


def wbik(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run([WBIK, *args], capture_output=True, text=True, timeout=timeout, env=USER_ENV)


def decoded(log, topic: str, schema: str) -> list:
    """The messages on ``topic`` the live log holds so far (none until a chunk with its schema is flushed)."""
    contents = read_log(log)
    if schema not in contents.schemas:
        return []
    cls = decoder_for(schema, contents.schemas[schema])
    return [cls.FromString(m.data) for m in contents.messages if m.topic == topic]


def test_walk_without_a_terminal_prints_a_summary_and_moves_the_robot(served):
    ep, _ = served
    line = next(
        ln for ln in readme_block_after("**2. Walk.**").splitlines() if ln.startswith("wbik walk --vx"))
    argv = shlex.split(line, comments=True)[1:]
    argv[argv.index("--duration") + 1] = "2"  # the README's walk, shorter
    out = wbik(*argv, "--connect", ep)
    assert out.returncode == 0, out.stderr
    m = SUMMARY.search(out.stdout)
    assert m, out.stdout
    sent, setpoints, states, distance, turned, missed = m.groups()
    assert int(sent) >= 90 and int(setpoints) > 500 and int(states) > 500  # 2 s at 50 Hz; 500 Hz back
    assert float(distance) > 0.2 and abs(int(turned)) > 10  # vx 0.3 m/s, wz 0.4 rad/s
    assert int(missed) <= int(states)


def test_walk_without_a_stream_says_so(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([WBIK, "serve", "--listen", ep, "--no-log", "--no-stream"],
                            stdout=subprocess.PIPE, text=True, env=USER_ENV)
    try:
        proc.stdout.readline()
        out = wbik("walk", "--connect", ep, "--vx", "0.3", "--duration", "1", "--wait", "1")
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert out.returncode == 3 and out.stderr.count("\n") == 1
    assert "no state on wbik/go1/state within 1 s" in out.stderr


def _publish_states(router: str, stop: threading.Event, missed_from: int, joints: bool) -> None:
    """Stand in for a walking stream: RobotStates at 200 Hz whose missed_total starts at a service's
    lifetime count and grows by one every 20 states; joint setpoints only when ``joints``."""
    import zenoh

    with zenoh.open(protocol.session_config("peer", connect=[router])) as s:
        pub, jpub = s.declare_publisher(protocol.state("go1")), s.declare_publisher(protocol.joints("go1"))
        k = 0
        while not stop.is_set():
            st = stream_pb2.RobotState(tick=k)
            st.timing.missed_total = missed_from + k // 20
            st.base.orientation.w = 1.0
            pub.put(st.SerializeToString())
            if joints:
                jpub.put(stream_pb2.JointSetpoints(tick=k).SerializeToString())
            k += 1
            time.sleep(0.005)


@pytest.mark.parametrize("joints", [True, False])
def test_walk_counts_this_walks_missed_ticks_and_fails_without_setpoints(router, joints):
    stop = threading.Event()
    t = threading.Thread(target=_publish_states, args=(router, stop, 100_000, joints), daemon=True)
    t.start()
    try:
        out = wbik("walk", "--connect", router, "--vx", "0.3", "--duration", "1")
    finally:
        stop.set()
        t.join(10)
    m = SUMMARY.search(out.stdout)
    assert m, out.stdout + out.stderr
    states, missed = int(m.group(3)), int(m.group(6))
    assert 0 < missed <= states // 20 + 1  # this walk's share, not the 100,000 the "service" missed before
    assert float(m.group(4)) == 0.0  # these states never move the base
    if joints:
        assert out.returncode == 1 and "the robot never moved" in out.stderr
    else:
        assert out.returncode == 3 and "no joint setpoints came back on wbik/go1/joints" in out.stderr
    assert out.stderr.count("\n") == 1


def test_info_lists_the_model_and_the_service_answers_the_same(served):
    ep, _ = served
    robot = load_robot("go1")
    text = wbik("info")
    assert text.returncode == 0, text.stderr
    for foot in robot.feet:
        assert re.search(rf"^  {foot}\s+\(\+?-?\d", text.stdout, re.M), text.stdout
    for k, name in enumerate(robot.joint_names):
        row = re.search(rf"^  {name}\s+([-+]\d+\.\d+)\s+([-+]\d+\.\d+)", text.stdout, re.M)
        assert (
            row
            and abs(float(row.group(1)) - robot.q_min[k]) < 1e-3
            and abs(float(row.group(2)) - robot.q_max[k]) < 1e-3
        ), name
    local = json.loads(wbik("info", "--json").stdout)
    remote = json.loads(wbik("info", "--remote", "--connect", ep, "--json").stdout)
    assert remote.pop("namespace") == "go1" and local.pop("namespace", "") == ""
    assert remote == local
    stand = Configuration(robot, robot.q_stand)
    for foot in local["feet"]:
        p = foot["standing_position"]
        assert max(abs(a - b) for a, b in zip([p.get("x", 0.0), p.get("y", 0.0), p.get("z", 0.0)],
                                              stand.position(foot["frame"]))) < 1e-12
    assert [j["name"] for j in local["joints"]] == robot.joint_names and len(local["frames"]) > len(robot.joint_names)


def test_feet_from_the_readme_lifts_the_foot_and_puts_it_back(served):
    """After the README's walk the robot stands elsewhere: the README's relative target is still reached."""
    ep, log = served
    block = readme_block_after("**2. Walk.**").splitlines()
    walk = shlex.split(next(ln for ln in block if ln.startswith("wbik walk --vx")), comments=True)[1:]
    walk[walk.index("--duration") + 1] = "2"
    assert wbik(*walk, "--connect", ep).returncode == 0
    argv = shlex.split(next(ln for ln in block if ln.startswith("wbik feet")), comments=True)[1:]
    assert "--relative" in argv
    out = wbik(*argv, "--connect", ep, "--duration", "1.5")
    assert out.returncode == 0, out.stderr
    target = re.search(r"wbik feet: FL_foot target \((\S+), (\S+), (\S+)\) m in the world frame", out.stdout)
    assert target and float(target.group(1)) > 0.5, out.stdout  # ahead of the stand: the walk moved the robot
    m = re.search(r"wbik feet: FL_foot at \(.*\), (\d+\.\d) mm from its target \(planned: open loop", out.stdout)
    assert m and float(m.group(1)) < 10.0, out.stdout

    def put_back():  # the last command the log holds (live: flushed so far) is the empty one
        cmds = decoded(log, "/wbik/go1/cmd/feet", "wbik.v1.FeetCommand")
        return len(cmds) >= 20 and len(cmds[-1].feet) == 0 and cmds
    assert wait_until(put_back, 10.0)
    cmds = put_back()
    assert [t.frame for t in cmds[0].feet] == ["FL_foot"] and all(len(c.feet) == 1 for c in cmds[:-1])
    assert cmds[0].feet[0].position.z == pytest.approx(0.02 + 0.06, abs=1e-6)  # 6 cm above its stand


def test_solve_method_and_restarts_reach_the_service(served):
    ep, log = served
    feet = ["--foot", "FL_foot=0.1881,0.1268,0.03", "--foot", "FR_foot=0.1881,-0.1268,0",
            "--foot", "RL_foot=-0.1881,0.1268,0", "--foot", "RR_foot=-0.1881,-0.1268,0"]
    out = wbik("solve", "--connect", ep, *feet, "--base", "0,0,0.2648", "--method", "dls",
               "--restarts", "3", "--max-iterations", "300", "--tolerance", "1e-5")
    assert out.returncode in (0, 1), out.stderr
    assert json.loads(out.stdout)["request_id"]
    unknown = wbik("solve", "--connect", ep, *feet, "--method", "magic")
    assert unknown.returncode == 2 and "ERROR_CODE_UNKNOWN_METHOD" in unknown.stderr
    # flushed
    assert wait_until(lambda: len(decoded(log, "/wbik/go1/solve/request", "wbik.v1.SolveRequest")) == 2, 10.0)
    (req, _) = decoded(log, "/wbik/go1/solve/request", "wbik.v1.SolveRequest")
    assert (req.options.method, req.options.restarts, req.options.max_iterations,
            req.options.tolerance) == ("dls", 3, 300, 1e-5)


def test_the_progress_bar_shows_the_walks_own_missed_ticks():
    from wbik.core.walking import BaseCommand
    from wbik.server.cli.walk import progress_line

    st = stream_pb2.RobotState(gait="trot")
    st.timing.missed_total = 100_005
    line = progress_line(1.0, 2.0, 0, 1, BaseCommand(vx=0.3), st, missed_before=100_000)
    assert line.endswith("missed 5"), line
