"""`wbik view` as a user starts and stops it: loopback only by default, and nothing left behind.

The viewer runs as the real command in its own process, joined to a real router. Its web page
must listen on 127.0.0.1 (not every interface), and SIGINT, SIGTERM or SIGHUP must end it with
its port free again and no child process left.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

from conftest import free_port
from helpers import USER_ENV, WBIK, wait_until


def listening(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN state that process ``pid`` holds (from /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for row in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            cols = row.split()
            local, state, inode = cols[1], cols[3], cols[9]
            if state == "0A" and inode in inodes:
                addr, port = local.split(":")
                if width == 8:
                    ip = ".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0))
                else:
                    ip = "::" if set(addr) == {"0"} else addr
                out.append((ip, int(port, 16)))
    return out


def children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def port_free(port: int) -> bool:
    """True when a server could listen on ``port`` again. SO_REUSEADDR, as servers set it: the
    connections the test's page request left in TIME_WAIT do not count, a listener would."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
            return True
        except OSError:
            return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_view_listens_on_loopback_and_cleans_up_on_every_signal(router, sig):
    port = free_port()
    proc = subprocess.Popen([WBIK, "view", "--connect", router, "--sticks", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=USER_ENV)
    try:
        line = ""
        deadline = time.monotonic() + 60
        while "open http" not in line and time.monotonic() < deadline and proc.poll() is None:
            line = proc.stdout.readline()
        assert f"open http://127.0.0.1:{port}/static/" in line, line
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/static/", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        sockets = listening(proc.pid)
        assert ("127.0.0.1", port) in sockets, sockets
        # the page and meshcat's command socket: loopback only
        assert all(ip == "127.0.0.1" for ip, _ in sockets), sockets
        assert children(proc.pid) == []  # meshcat's server runs inside the viewer, not as an orphanable child
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, proc.stdout.read()
    assert wait_until(lambda: port_free(port), 10.0)


def test_view_host_and_port_flags(router):
    port = free_port()
    with socket.socket() as held:  # the port is taken: one line, exit 2
        held.bind(("127.0.0.1", port))
        held.listen()
        out = subprocess.run([WBIK, "view", "--connect", router, "--sticks", "--port", str(port)],
                             capture_output=True, text=True, timeout=60, env=USER_ENV)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert f"cannot serve the viewer on 127.0.0.1:{port}" in out.stderr
    zmq_port = free_port()
    with socket.socket() as held:  # the drawing socket's port is taken: one line, exit 2
        held.bind(("127.0.0.1", zmq_port))
        held.listen()
        out = subprocess.run([WBIK, "view", "--connect", router, "--sticks", "--port", str(free_port()),
                              "--zmq-port", str(zmq_port)], capture_output=True, text=True, timeout=60, env=USER_ENV)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert f"cannot bind the viewer's drawing socket on 127.0.0.1:{zmq_port}" in out.stderr


def _hold(port: int) -> socket.socket | None:
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", port))
        s.listen()
        return s
    except OSError:  # another viewer on this machine holds it already: the same situation
        s.close()
        return None


@pytest.mark.parametrize("zmq_flag", [False, True])
def test_the_drawing_socket_is_on_loopback_and_meshcats_port_6000_does_not_matter(router, zmq_flag):
    """meshcat's own default (6000, then 6001, ... on the page's host, a line on stderr for each
    one taken) is not used: the drawing socket binds 127.0.0.1 only, at --zmq-port or a free port,
    also when the page is served on another address (127.0.0.2, loopback too), and nothing stray
    reaches stdout or stderr."""
    held = _hold(6000)
    zmq_port = free_port() if zmq_flag else 0
    argv = [WBIK, "view", "--connect", router, "--sticks", "--port", str(free_port()), "--host", "127.0.0.2"]
    if zmq_flag:
        argv += ["--zmq-port", str(zmq_port)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=USER_ENV)
    try:
        line = proc.stdout.readline()
        assert "open http" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
        sockets = listening(proc.pid)
        drawing = [(ip, p) for ip, p in sockets if ip != "127.0.0.2"]
        assert len(drawing) == 1 and drawing[0][0] == "127.0.0.1", sockets
        if zmq_port:
            assert drawing[0][1] == zmq_port, sockets
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        if held is not None:
            held.close()
    assert proc.returncode == 0
    assert err == "" and out == "", (out, err)
