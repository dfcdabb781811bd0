"""What a command imports before it does anything: a client command none of the IK core, the core
none of the QP solvers it is not asked for. Each check runs in a fresh interpreter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(str(ROOT / d) for d in ("service", "clients"))}
HEAVY = ("wbik.core", "wbik.server.app", "numpy", "pinocchio", "scipy", "qpsolvers", "mujoco", "mcap")


def loaded_after(script: str, watch: tuple[str, ...]) -> list[str]:
    """The modules of ``watch`` loaded once ``script`` ran in a fresh interpreter."""
    code = textwrap.dedent(script) + textwrap.dedent(f"""
        import json, sys
        print(json.dumps(sorted(m for m in {watch!r} if m in sys.modules)))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=ENV)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("command", ["solve", "info", "feet"])
def test_a_client_command_imports_nothing_of_the_service(command):
    script = f"""
        import contextlib, io
        from wbik_client.cli import build_parser
        argv = [{command!r}, "--help"]
        with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
            build_parser(argv).parse_args(argv)
    """
    assert loaded_after(script, HEAVY) == []


def test_a_service_command_registers_itself_alone():
    script = """
        from wbik_client.cli import build_parser
        parser = build_parser(["-v", "log", "info", "x.mcap"])
        args = parser.parse_args(["-v", "log", "info", "x.mcap"])
        assert args.command == "log" and args.verbose and args.log == ["x.mcap"], args
    """
    loaded = loaded_after(script, ("wbik.server.cli.log", "wbik.server.cli.serve", "wbik.sim.cli", "mujoco",
                                   "wbik.core"))
    assert loaded == ["wbik.server.cli.log"]


def test_without_a_command_every_command_is_listed():
    from wbik_client.cli import CLIENT_COMMANDS, OPTIONAL_COMMAND_MODULES, SERVER_COMMANDS, build_parser, command_of

    assert command_of([]) is None and command_of(["--help"]) is None and command_of(["bogus"]) is None
    assert command_of(["-v", "serve", "--no-log"]) == "serve"
    sub = next(a for a in build_parser(["--help"])._actions if a.dest == "command")
    assert set(sub.choices) == {"solve", *CLIENT_COMMANDS, *SERVER_COMMANDS, *OPTIONAL_COMMAND_MODULES}


def test_the_core_imports_no_qp_solver_until_one_is_asked_for():
    script = """
        import wbik.core
        from wbik.core import load_robot
        load_robot("go1")
    """
    lazy = ("qpsolvers", "scipy.sparse", "scipy.spatial", "scipy.optimize", "osqp", "proxsuite")
    assert loaded_after(script, lazy) == []
    script += """
        backends = wbik.core.available_backends()
        assert {"daqp", "proxqp", "osqp"} <= set(backends), backends
    """
    assert loaded_after(script, ("qpsolvers",)) == ["qpsolvers"]
