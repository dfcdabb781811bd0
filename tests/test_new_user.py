"""What a new user meets, step by step as the README gives them, each as the real command.

A robot of one's own given as a URDF path to `wbik serve` and `wbik sim` alike; every command's
``--help`` naming the exit codes it really returns, from the one table.
"""

from __future__ import annotations

import re
import signal
import subprocess
from pathlib import Path

import pytest

from conftest import free_port
from helpers import USER_ENV, WBIK
from wbik.core import load_robot

from wbik_client.cli_support import Exit


def wbik(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run([WBIK, *args], capture_output=True, text=True, timeout=timeout, env=USER_ENV)


def hyq_urdf() -> str:
    """A URDF that is not one of wbik's named robots: example-robot-data's HyQ."""
    path = load_robot("go1").urdf_path.parents[2] / "hyq_description" / "robots" / "hyq_no_sensors.urdf"
    assert path.is_file(), path
    return str(path)


def help_exit_codes(command: str) -> dict[int, str]:
    out = wbik(command, "--help")
    assert out.returncode == 0, out.stderr
    section = out.stdout.split("exit codes:\n", 1)[1]
    return {int(m.group(1)): m.group(2) for m in re.finditer(r"^  (\d)  (.+)$", section, re.M)}


@pytest.mark.slow
def test_a_urdf_path_runs_in_serve_and_sim_under_its_robot_name(tmp_path):
    """`wbik serve --robot PATH` and `wbik sim --robot PATH` meet on wbik/<the URDF's robot name>/."""
    urdf = hyq_urdf()
    ep = f"tcp/127.0.0.1:{free_port()}"
    serve = subprocess.Popen([WBIK, "serve", "--robot", urdf, "--listen", ep, "--no-log"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=USER_ENV)
    try:
        assert "serving wbik/hyq/solve for hyq" in serve.stdout.readline()
        sim = wbik("sim", "--robot", urdf, "--connect", ep, "--duration", "1", "--view", "none")
    finally:
        serve.send_signal(signal.SIGTERM)
        serve.communicate(timeout=30)
    assert sim.returncode == 0, sim.stderr
    assert "wbik/hyq/joints → wbik/hyq/measured" in sim.stdout, sim.stdout
    applied = int(re.search(r"(\d+) setpoints applied", sim.stdout).group(1))
    assert applied > 100, sim.stdout  # the stream drove the simulated HyQ


def test_sim_help_names_the_exit_codes_it_returns():
    codes = help_exit_codes("sim")
    assert set(codes) == {Exit.OK, Exit.NOT_MET, Exit.USAGE, Exit.UNREACHABLE}
    assert "no router" in codes[Exit.UNREACHABLE] and "could not start" in codes[Exit.USAGE]
    no_router = wbik("sim", "--connect", f"tcp/127.0.0.1:{free_port()}", "--view", "none")
    assert no_router.returncode == Exit.UNREACHABLE, no_router.stderr
    assert no_router.stderr.startswith("wbik sim: error: no Zenoh router reachable")


@pytest.mark.slow
def test_a_humanoid_says_it_walks_and_a_walk_it_refuses_is_a_mistake_with_the_services_reason(tmp_path):
    """Talos walks with the biped gait: its start line says so, `wbik walk --vx 0.9` (beyond its envelope)
    is exit 2 with the service's own reason (not "an access policy"), and one solve is "1 request"."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    serve = subprocess.Popen([WBIK, "serve", "--robot", "talos", "--listen", ep, "--no-log", "--no-cpu-latency"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=USER_ENV)
    try:
        assert "serving wbik/talos/solve" in serve.stdout.readline()
        stream_line = serve.stdout.readline()
        assert "(biped gait walk, terrain flat)" in stream_line, stream_line
        walk = wbik("walk", "--robot", "talos", "--connect", ep, "--vx", "0.9", "--duration", "1")
        assert walk.returncode == Exit.USAGE, walk.stderr
        assert walk.stderr.count("\n") == 1 and "wbik walk: error: the service rejected" in walk.stderr
        assert "outside the walking envelope of robot 'talos'" in walk.stderr and "access policy" not in walk.stderr
        solve = wbik("solve", "--robot", "talos", "--connect", ep, "--foot", "left_sole_link=0,0.1,0")
        assert solve.returncode in (Exit.OK, Exit.NOT_MET), solve.stderr
    finally:
        serve.send_signal(signal.SIGTERM)
        out, _ = serve.communicate(timeout=30)
    assert "wbik: stopped after 1 request; log off finished" in out, out


def test_the_readmes_pictures_exist_and_make_images_regenerates_them():
    from helpers import README, ROOT

    pictures = re.findall(r"!\[[^\]]+\]\((docs/images/[^)]+\.png)\)", README.read_text())
    assert "docs/images/walk.png" in pictures and any("plot-" in p for p in pictures)
    for p in pictures:
        data = (ROOT / p).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, p
    make = (ROOT / "Makefile").read_text()
    target = make[make.index("\nimages:"):].split("\n\n")[0]
    assert "docs/images/render.py" in target and "MUJOCO_GL=egl" in target
    script = (ROOT / "docs" / "images" / "render.py").read_text()
    assert all(Path(p).name in script for p in pictures)
