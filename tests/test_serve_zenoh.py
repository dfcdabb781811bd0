"""`wbik serve` on the network as the README describes it: a service joining a router listens
nowhere unless asked (no process of it: the supervisor, the log writer, the workers), and its
start line says where it listens and which routers it joined;
`--config FILE.toml` gives the flags, and a flag on the command line wins over the file."""

from __future__ import annotations

import re
import signal
import subprocess

from conftest import free_port
from helpers import REFERENCE, USER_ENV, WBIK, readme_block_after
from test_view import children, listening


def listening_tree(pid: int) -> list[tuple[str, int]]:
    """The TCP listeners of process ``pid`` and of all its descendants (wbik serve's workers)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out += listening(p)
        todo += children(p)
    return sorted(out)


def start(*args: str, cwd=None) -> tuple[subprocess.Popen, list[str]]:
    proc = subprocess.Popen([WBIK, "serve", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=USER_ENV, cwd=cwd)
    lines = [proc.stdout.readline()]
    if "--no-stream" not in args and "serving" in lines[0]:
        lines.append(proc.stdout.readline())
    return proc, lines


def stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    return out


def test_a_service_joining_a_router_listens_nowhere_and_names_it(router):
    proc, (line,) = start("--connect", router, "--no-log", "--no-stream")
    try:
        assert f"zenoh peer, listening nowhere; joined {router} (1 router reached)" in line, line
        assert children(proc.pid), "wbik serve runs its workers as processes"
        assert listening_tree(proc.pid) == []  # no TCP listener at all (Zenoh's peer default would be every interface)
    finally:
        stop(proc)


def test_a_joining_service_listens_where_asked(router):
    port = free_port()
    proc, (line,) = start("--connect", router, "--listen", f"tcp/127.0.0.1:{port}", "--no-log", "--no-stream")
    try:
        assert f"listening on tcp/127.0.0.1:{port}; joined {router}" in line, line
        # once: the solve worker's, the stream worker listens nowhere
        assert listening_tree(proc.pid) == [("127.0.0.1", port)]
    finally:
        stop(proc)


def test_joining_a_router_that_is_not_there_yet_says_so():
    dead = f"tcp/127.0.0.1:{free_port()}"
    proc, (line,) = start("--connect", dead, "--no-log", "--no-stream")
    try:
        assert f"joining {dead}: no router reached yet, retrying" in line, line
    finally:
        stop(proc)


def test_serve_config_file_from_the_readme_and_a_flag_over_it(tmp_path):
    port = free_port()
    toml = readme_block_after("flags on the command line override it:", REFERENCE)
    toml = toml.replace("127.0.0.1:7447", f"127.0.0.1:{port}")
    (tmp_path / "serve.toml").write_text(toml)
    (command,) = [
        ln.strip() for ln in readme_block_after_indented("    wbik serve --config").splitlines() if ln.strip()
    ]
    argv = command.split("#")[0].split()[2:]  # after "wbik serve"
    assert argv == ["--config", "serve.toml", "--rate", "250"], argv
    proc, (first, stream) = start(*argv, cwd=tmp_path)
    try:
        assert f"listening on tcp/127.0.0.1:{port}" in first, first  # listen from the file
        # log-dir from the file (relative to the working folder)
        assert re.search(r"log logs/\S+\.mcap", first), first
        assert "at 250 Hz" in stream and "terrain bumps" in stream, stream  # rate from the flag, terrain from the file
    finally:
        stop(proc)
    (log,) = (tmp_path / "logs").glob("*.mcap")
    from wbik.server.mcaplog.reading import read_log

    assert not any(m.topic == "/robot_description" for m in read_log(log).messages)  # no-log-visuals = true
    # a flag over the file's log-dir
    proc, (first, stream) = start("--config", "serve.toml", "--log-dir", "other", cwd=tmp_path)
    try:
        assert "at 500 Hz" in stream and "terrain bumps" in stream, stream  # the rest from the file
    finally:
        stop(proc)
    (log,) = (tmp_path / "other").glob("*.mcap")  # the flag, not the file's log-dir
    assert not list((tmp_path / "logs").glob("*.mcap"))[1:]


def readme_block_after_indented(prefix: str) -> str:
    """An indented (four-space) command line of the reference starting with ``prefix``."""
    for line in REFERENCE.read_text().splitlines():
        if line.startswith(prefix):
            return line
    raise AssertionError(f"docs/reference.md has no line starting with {prefix!r}")


def test_a_fixed_base_arm_is_served_without_a_stream_and_says_so():
    proc, lines = start("--robot", "planar2", "--no-log", "--listen", f"tcp/127.0.0.1:{free_port()}")
    try:
        assert "serving wbik/planar2/solve for planar2 (2 joints)" in lines[0], lines
        assert lines[1].strip() == "wbik: walking stream off: planar2 has a fixed base (solve queryable only)", lines
    finally:
        stop(proc)
