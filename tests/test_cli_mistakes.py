"""The common mistakes, typed as a user types them: one line on stderr, the documented exit code.

Each case runs the real ``wbik`` command in a subprocess and checks the exit code against the
README's table (2: a mistake in the command or its input; 3: nothing answered), that stderr is
exactly one line naming the problem, and that no traceback appears.
"""

from __future__ import annotations

import json
import socket
import subprocess
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import free_port
from helpers import USER_ENV, WBIK

FEET = ["--foot", "FL_foot=0.19,0.13,0.02", "--foot", "FR_foot=0.19,-0.13,0",
        "--foot", "RL_foot=-0.19,0.13,0", "--foot", "RR_foot=-0.19,-0.13,0"]


def wbik(*args: str, cwd=None, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([WBIK, *args], capture_output=True, text=True, timeout=timeout, env=USER_ENV, cwd=cwd)


def one_line(out: subprocess.CompletedProcess, *needles: str) -> str:
    err = out.stderr
    assert "Traceback" not in err, err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    for n in needles:
        assert n in err, (n, err)
    return err


def run_all(cases: dict[str, list[str]], cwd=None) -> dict[str, subprocess.CompletedProcess]:
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {name: pool.submit(wbik, *argv, cwd=cwd) for name, argv in cases.items()}
        return {name: f.result() for name, f in futures.items()}


def test_no_router_reachable_is_exit_3_in_one_line(tmp_path):
    """solve, walk, view, replay, feet, info --remote with nothing listening at --connect."""
    dead = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "x.mcap"
    from wbik.server.mcaplog.writer import McapLog
    from wbik.v1 import solve_pb2

    with McapLog(log) as m:  # a log with one request, for replay
        m.log("/wbik/go1/solve/request", solve_pb2.SolveRequest,
              solve_pb2.SolveRequest(request_id="r1").SerializeToString(), 1, None)
    cases = {
        "solve": ["solve", "--connect", dead, *FEET],
        "walk": ["walk", "--connect", dead, "--vx", "0.3", "--duration", "1"],
        "view": ["view", "--connect", dead, "--sticks", "--port", str(free_port())],
        "replay": ["replay", str(log), "--connect", dead],
        "feet": ["feet", "--connect", dead, "--foot", "FL_foot=0.25,0.13,0.08"],
        "info": ["info", "--remote", "--connect", dead],
        "sim": ["sim", "--connect", dead, "--view", "none"],
    }
    for name, out in run_all(cases).items():
        assert out.returncode == 3, (name, out.stderr)
        one_line(out, f"wbik {name}: error: no Zenoh router reachable at {dead}")


def test_mistakes_in_flags_and_files_are_exit_2_in_one_line(tmp_path):
    (tmp_path / "typo.json").write_text('{"request_id": "r1", "feet": [{"frame": "FL_foot", "postion": {"x": 0.2}}]}')
    (tmp_path / "bad.toml").write_text('robot = "go1"\nlog_dri = "logs"\n')
    dead = f"tcp/127.0.0.1:{free_port()}"  # never reached: each mistake is found before connecting
    cases = {
        "foot-two-numbers": (["solve", "--connect", dead, "--foot", "FL_foot=0.2,0.1"],
                             "--foot FL_foot: expected 3 numbers"),
        "foot-no-equals": (["solve", "--connect", dead, "--foot", "FL_foot"], "expected FRAME=X,Y,Z"),
        "foot-not-numbers": (["solve", "--connect", dead, "--foot", "FL_foot=a,b,c"], "is not a list of numbers"),
        "base-nan": (["solve", "--connect", dead, "--foot", "FL_foot=0.2,0.1,0", "--base", "0,0,nan"], "--base"),
        "missing-request": (["solve", "--connect", dead, "--request", str(tmp_path / "nope.json")], "No such file"),
        "request-typo": (["solve", "--connect", dead, "--request", str(tmp_path / "typo.json")],
                         "is not a SolveRequest in protobuf JSON"),
        "serve-unknown-robot": (["serve", "--robot", "dog9000", "--no-log"], "unknown robot 'dog9000'"),
        "info-unknown-robot": (["info", "--robot", "dog9000"], "unknown robot 'dog9000'"),
        "view-unknown-robot": (["view", "--robot", "dog9000", "--connect", dead], "unknown robot 'dog9000'"),
        "demo-fixed-base": (["demo", "--robot", "planar2"], "planar2 has a fixed base"),
        "demo-log-dir": (["demo", "--log-dir", "/proc/wbik-no-such-dir"],
                         "cannot write the log at /proc/wbik-no-such-dir: No such file or directory"),
        "serve-bad-terrain": (["serve", "--terrain", "lava:3", "--no-log"], "lava"),
        "serve-bad-walk-rate": (["serve", "--log-walk-visual-rate", "-1", "--no-log"], "--log-walk-visual-rate must"),
        "serve-bad-visual-rate": (["serve", "--log-visual-rate", "nan", "--no-log"], "--log-visual-rate must"),
        # argparse's own refusals: one line too (the usage block is --help's)
        "serve-latency-not-a-number": (["serve", "--measurement-latency", "abc", "--no-log"],
                                       "wbik serve: error: argument --measurement-latency: invalid float value: 'abc'"),
        "walk-vx-not-a-number": (["walk", "--vx", "fast", "--connect", dead], "wbik walk: error: argument --vx"),
        "solve-unknown-flag": (["solve", "--nope", "--connect", dead], "unrecognized arguments: --nope"),
        "no-command": ([], "wbik: error: the following arguments are required: command"),
        "serve-bad-measurement-latency": (["serve", "--measurement-latency", "0.05", "--no-log"],
                                          "measurement latency must be >= 0 s and below the measurement timeout"),
        # values the log's writer would refuse in its own process (a traceback there, a service without a log)
        "serve-bad-flush": (["serve", "--log-flush", "0"], "--log-flush must be a time in seconds > 0, got 0.0"),
        "serve-bad-rotation": (["serve", "--log-max-duration", "-5"],
                               "--log-max-duration must be a time in seconds >= 0 (0: never rotate), got -5.0"),
        "serve-bad-size": (["serve", "--log-max-size=-3M"], "--log-max-size must be a size > 0"),
        "serve-bad-queue": (["serve", "--log-queue", "0", "--no-log"], "--log-queue must be a message count > 0"),
        # a log that cannot be created: the service never serves without it
        "serve-log-unwritable": (["serve", "--log", "/proc/wbik-nope.mcap", "--listen", dead],
                                 "cannot write the log at /proc/wbik-nope.mcap: No such file or directory"),
        "serve-log-unwritable-in-process": (["serve", "--log", "/proc/wbik-nope.mcap", "--log-in-process",
                                             "--listen", dead],
                                            "cannot write the log at /proc/wbik-nope.mcap: No such file or directory"),
        "serve-bad-config": (["serve", "--config", str(tmp_path / "bad.toml")],
                             "wbik serve: error: --config"),
        "serve-bad-config-key": (["serve", "--config", str(tmp_path / "bad.toml")],
                                 "'log_dri' is not a flag of `wbik serve` (did you mean 'log-dir'?)"),
        "walk-bad-gait": (["walk", "--gait", "gallop", "--connect", dead], "wbik walk: error: --gait: unknown gait"),
        "solve-missing-urdf": (["solve", "--robot", str(tmp_path / "nope.urdf"), "--connect", dead, *FEET],
                               "wbik solve: error: --robot"),
        "walk-missing-script": (["walk", str(tmp_path / "walk.json"), "--connect", dead], "No such file"),
        "plot-missing-log": (["plot", str(tmp_path / "none.mcap")], "no such file"),
        "log-info-not-mcap": (["log", "info", str(tmp_path / "typo.json")], "is not an MCAP file"),
        "sim-bad-terrain": (["sim", "--terrain", "lava:3", "--connect", dead], "wbik sim: error: unknown terrain"),
        "sim-unknown-robot": (["sim", "--robot", "dog9000", "--connect", dead], "wbik sim: error: unknown robot"),
        "sim-bad-push": (["sim", "--push", "1,2", "--connect", dead], "wbik sim: error: "),
        "sim-fixed-base": (["sim", "--robot", "planar2", "--connect", dead], "wbik sim: error: robot 'planar2' has a"),
    }
    results = run_all({k: v[0] for k, v in cases.items()}, cwd=tmp_path)
    for name, (_, needle) in cases.items():
        out = results[name]
        assert out.returncode == 2, (name, out.stderr)
        one_line(out, needle)


def test_a_port_in_use_is_exit_2_in_one_line(tmp_path):
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        out = wbik("serve", "--listen", f"tcp/127.0.0.1:{port}", "--no-log")
    assert out.returncode == 2
    one_line(out, f"cannot listen on tcp/127.0.0.1:{port}: the port is in use")


def test_an_error_reply_and_no_service_are_told_apart(router, service):
    """An ErrorReply is the user's mistake (2); a namespace nobody serves is nothing answering (3)."""
    bad = wbik("solve", "--connect", router, "--foot", "hand=0,0,0")
    assert bad.returncode == 2
    one_line(bad, "ERROR_CODE_UNKNOWN_FRAME (feet[0].frame)")
    nobody = wbik("solve", "--connect", router, "--namespace", "nobody", *FEET, "--timeout", "1")
    assert nobody.returncode == 3
    # the query ends at once with no reply (nothing serves the key, or a policy refused it): said so, not "within 1 s"
    one_line(nobody, "no wbik service answered on 'wbik/nobody/solve': the query ended after 0.")
    ok = wbik("solve", "--connect", router, *FEET, "--base", "0,0,0.26")
    assert ok.returncode == 0 and json.loads(ok.stdout)["status"] == "SOLVE_STATUS_CONVERGED", ok.stderr
    # the robot given as the URDF path the service was started with: its namespace is the URDF's robot name
    urdf = str(service.robot.urdf_path)
    by_path = wbik("solve", "--connect", router, "--robot", urdf, *FEET, "--base", "0,0,0.26")
    assert by_path.returncode == 0 and json.loads(by_path.stdout)["status"] == "SOLVE_STATUS_CONVERGED", by_path.stderr


@pytest.mark.parametrize("argv", [["solve", "--timeout", "0"], ["walk", "--rate", "0"],
                                  ["feet", "--foot", "FL_foot=0,0,0", "--duration", "-1"]])
def test_values_out_of_their_domain_are_exit_2(argv):
    out = wbik(*argv, "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert out.returncode == 2, out.stderr
    one_line(out)
