"""The client alone: ``wbik_client`` with eclipse-zenoh and protobuf only, against a real service.

Each check runs in a fresh interpreter whose import system refuses the service's part of wbik
(``wbik.server``, ``wbik.core``) and everything only it needs (numpy, pinocchio, placo, the QP
solvers, mcap, meshcat, matplotlib, mujoco), as on a machine where only ``pip install wbik`` ran. The
service runs in this process, as a peer of a real router on loopback.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from wbik.server.app import AppOptions, ServiceApp
from wbik.server.zenoh_config import ZenohOptions

from wbik_client import WbikClient, protocol

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(str(ROOT / d) for d in ("service", "clients"))}

BLOCKED = ("wbik.server", "wbik.core", "numpy", "pinocchio", "placo", "qpsolvers", "proxsuite", "osqp", "daqp",
           "mcap", "mcap_protobuf", "foxglove_schemas_protobuf",
           "example_robot_data", "meshcat", "matplotlib", "mujoco", "hppfcl", "coal")

# Prepended to every script: a meta-path finder that refuses the modules above (and their submodules).
BLOCKER = f"""
import importlib.abc, sys
BLOCKED = {BLOCKED!r}
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + ".") for b in BLOCKED):
            raise ModuleNotFoundError(f"No module named {{name!r}} (not installed: client only)", name=name)
        return None
sys.meta_path.insert(0, Refuse())
"""


def run_client(script: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER + textwrap.dedent(script)],
                          capture_output=True, text=True, timeout=timeout, env=ENV)


@pytest.fixture
def go1(router):
    app = ServiceApp(AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]), log_dir=None))
    with WbikClient("go1", connect=[router]) as c:
        assert c.wait_for_service(10.0)
    yield app
    app.close()


def test_the_blocker_refuses_the_server(tmp_path):
    out = run_client("import wbik.server.app")
    assert out.returncode != 0 and "not installed: client only" in out.stderr
    out = run_client("import numpy")
    assert out.returncode != 0 and "No module named 'numpy'" in out.stderr


def test_client_alone_solves_and_reads_info_from_a_real_service(router, go1):
    out = run_client(f"""
        import sys
        from wbik_client import WbikClient, protocol
        from wbik.v1 import info_pb2, solve_pb2
        with WbikClient("go1", connect=[{router!r}], timeout=10.0) as client:
            assert client.wait_for_service(10.0)
            reply = client.solve(feet={{"FL_foot": [0.1881, 0.1268, 0.03], "FR_foot": [0.1881, -0.1268, 0.0],
                                       "RL_foot": [-0.1881, 0.1268, 0.0], "RR_foot": [-0.1881, -0.1268, 0.0]}},
                                 base=([0, 0, 0.2648], [0, 0, 0, 1]))
            answer = next(iter(client.session.get(protocol.info("go1"), timeout=10.0)))
            info = info_pb2.RobotInfo.FromString(answer.ok.payload.to_bytes())
        loaded = sorted(m for m in sys.modules if any(m == b or m.startswith(b + ".") for b in BLOCKED))
        import json
        print(json.dumps([solve_pb2.SolveStatus.Name(reply.status), reply.max_residual, len(reply.joint_positions),
                          [f.frame for f in info.feet], loaded]))
    """)
    assert out.returncode == 0, out.stderr
    status, residual, n, feet, loaded = json.loads(out.stdout)
    assert status == "SOLVE_STATUS_CONVERGED" and residual < 1e-6 and n == 12
    assert feet == ["FL_foot", "FR_foot", "RL_foot", "RR_foot"] and loaded == []


def test_client_alone_offers_its_commands_and_names_what_the_others_need(router, go1):
    feet = ["--foot", "FL_foot=0.1881,0.1268,0.03", "--foot", "FR_foot=0.1881,-0.1268,0",
            "--foot", "RL_foot=-0.1881,0.1268,0", "--foot", "RR_foot=-0.1881,-0.1268,0"]
    out = run_client(f"""
        import contextlib, io, json, sys
        from wbik_client.cli import main, SERVER_COMMANDS
        results = {{}}
        for name, argv in [("solve", ["solve", "--connect", {router!r}, *{feet!r}, "--base", "0,0,0.2648"]),
                           ("info-remote", ["info", "--remote", "--connect", {router!r}, "--json"]),
                           ("info-local", ["info", "--robot", "go1"]),
                           *[(c, [c, "--robot", "go1"]) for c in SERVER_COMMANDS]]:
            stdout, stderr = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                code = main(argv)
            results[name] = [code, stdout.getvalue(), stderr.getvalue()]
        print(json.dumps(results))
    """)
    assert out.returncode == 0, out.stderr
    results = json.loads(out.stdout)
    code, stdout, _ = results["solve"]
    assert code == 0 and json.loads(stdout)["status"] == "SOLVE_STATUS_CONVERGED"
    code, stdout, _ = results["info-remote"]
    info = json.loads(stdout)
    assert code == 0 and info["robot"] == "go1" and info["namespace"] == "go1" and len(info["joints"]) == 12
    code, _, stderr = results["info-local"]
    assert code == 4 and len(stderr.strip().splitlines()) == 1 and "--remote" in stderr
    from wbik_client.cli import SERVER_COMMANDS

    for name in SERVER_COMMANDS:
        code, _, stderr = results[name]
        assert code == 4, (name, stderr)
        assert (
            stderr.count("\n") == 1
            and f"`wbik {name}` needs the service's part of wbik" in stderr
            and "pip install 'wbik[server]'" in stderr
        )


def test_a_full_install_offers_every_command():
    from wbik_client.cli import (
        CLIENT_COMMANDS,
        OPTIONAL_COMMAND_MODULES,
        SERVER_COMMAND_MODULES,
        SERVER_COMMANDS,
        build_parser,
    )

    def commands(parser):  # the functions a parser and its subcommands run
        if parser.get_default("func") is not None:
            yield parser.get_default("func")
        for action in parser._actions:
            if isinstance(action.choices, dict):
                for p in action.choices.values():
                    yield from commands(p)

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == {"solve", *CLIENT_COMMANDS, *SERVER_COMMANDS, *OPTIONAL_COMMAND_MODULES}
    for name in SERVER_COMMANDS:  # the real commands, not the client-only stand-ins
        assert {f.__module__ for f in commands(sub.choices[name])} == {SERVER_COMMAND_MODULES[name]}


def test_the_service_answers_on_the_clients_key_expressions(router, go1):
    """One definition of the protocol: what the service declares is what wbik_client.protocol names."""
    assert go1.service.key_solve == protocol.solve("go1")
    with WbikClient("go1", connect=[router]) as c:
        assert [r.ok is not None for r in c.session.get(protocol.info("go1"), timeout=5.0)] == [True]
        assert [r.ok.key_expr for r in c.session.liveliness().get(protocol.alive_any("go1"), timeout=5.0)] == [
            protocol.alive("go1", go1.service.instance)
        ]
