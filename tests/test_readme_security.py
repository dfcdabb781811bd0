"""The security guide's example (docs/security.md), step by step, through a real secured router.

Every file and command comes from docs/security.md: the users
file, the access policy, the openssl recipe for the certificates, `wbik serve` as a TLS router with
users and an access policy, and `wbik walk` as the commander alice, once with flags and once with
the guide's alice.json5. The only change is the port (a free one instead of 7447). alice's walks
move the robot; bob, an observer, is refused: his walk ends with "the robot never moved" (exit 1)
and his solve gets no answer (exit 3); the audit file says why.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess

import pytest

from conftest import free_port
from helpers import DOCS, USER_ENV, WBIK, readme_block_after, shell_lines
from wbik.server.mcaplog.reading import decoder_for, read_log

SECURITY = DOCS / "security.md"

pytestmark = [pytest.mark.skipif(shutil.which("openssl") is None,
                                 reason="needs the openssl CLI to make the certificates"), pytest.mark.slow]

WALKED = re.compile(r"the plan moved the base (\d+\.\d+) m")


def _port(text: str, port: int) -> str:
    return text.replace("127.0.0.1:7447", f"127.0.0.1:{port}")


def _run(line: str, cwd, timeout: float = 90.0) -> subprocess.CompletedProcess:
    argv = shlex.split(line, comments=True)
    if argv[0] == "wbik":
        argv[0] = WBIK
    return subprocess.run(argv, cwd=cwd, env=USER_ENV, capture_output=True, text=True, timeout=timeout)


def test_readme_security_example_commander_walks_observer_is_refused(tmp_path):
    port = free_port()
    (tmp_path / "users.txt").write_text(readme_block_after("one `user:password` per line", SECURITY))
    os.chmod(tmp_path / "users.txt", 0o600)
    (tmp_path / "access.json").write_text(readme_block_after("and `access.json`:", SECURITY))
    pki = readme_block_after("openssl makes them:", SECURITY)
    subprocess.run(["bash", "-e", "-c", pki], cwd=tmp_path, check=True, capture_output=True, timeout=60)
    (tmp_path / "alice.json5").write_text(_port(readme_block_after("`alice.json5`:", SECURITY), port))
    walk = readme_block_after("Then serve, and walk the robot as alice:", SECURITY)
    steps = [_port(line, port) for line in shell_lines(walk)]
    serve_line, *rest = steps
    assert serve_line.startswith("wbik serve") and serve_line.endswith("&"), serve_line
    argv = [WBIK, *shlex.split(serve_line.rstrip("&"))[1:], "--log", str(tmp_path / "run.mcap")]
    serve = subprocess.Popen(argv, cwd=tmp_path, env=USER_ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        first = serve.stdout.readline()
        assert "serving wbik/go1/solve" in first and f"tls/127.0.0.1:{port}" in first, first
        walks = []
        for line in rest:
            if line.startswith("echo "):
                subprocess.run(["bash", "-c", line], cwd=tmp_path, check=True)
                continue
            out = _run(line, tmp_path)
            walks.append(out)
            assert out.returncode == 0, (line, out.stdout, out.stderr)
            moved = WALKED.search(out.stdout)
            assert moved and float(moved.group(1)) > 0.3, out.stdout
        assert len(walks) == 2  # with flags, and with alice.json5
        # bob, an observer, with the same commands
        (tmp_path / "bob.pw").write_text("bob-secret\n")
        walk = next(line for line in rest if "--password-file alice.pw" in line)
        refused = _run(walk.replace("--user alice", "--user bob").replace("alice.pw", "bob.pw"), tmp_path)
        assert refused.returncode == 1, (refused.stdout, refused.stderr)
        assert "the plan moved the base 0.00 m" in refused.stdout and "the robot never moved" in refused.stderr
        assert refused.stderr.count("\n") == 1
        solve = _run(f"wbik solve --connect tls/127.0.0.1:{port} --tls-ca ca.pem --user bob --password-file bob.pw "
                     "--foot FL_foot=0.19,0.13,0.02 --timeout 2", tmp_path)
        assert solve.returncode == 3 and "no wbik service answered" in solve.stderr, solve.stderr
        ok = _run(f"wbik solve --connect tls/127.0.0.1:{port} --tls-ca ca.pem --user alice --password-file alice.pw "
                  "--foot FL_foot=0.1881,0.1268,0.03", tmp_path)
        assert ok.returncode == 0, ok.stderr
    finally:
        serve.send_signal(signal.SIGTERM)
        rest_out, _ = serve.communicate(timeout=30)
    assert serve.returncode == 0, rest_out
    audit = (tmp_path / "acl.log").read_text()
    assert re.search(r"Username\(bob\).*is unauthorized to Put \(ingress\) on wbik/go1/cmd/base", audit)
    assert not re.search(r"Username\(alice\).*is unauthorized to Put \(ingress\) on wbik/go1/cmd/base", audit)
    # The log agrees: the planned base went forward by both of alice's walks (0.3 m/s, 3 s each).
    contents = read_log(tmp_path / "run.mcap")
    state_cls = decoder_for("wbik.v1.RobotState", contents.schemas["wbik.v1.RobotState"])
    last = state_cls.FromString([m for m in contents.messages if m.topic == "/wbik/go1/state"][-1].data)
    assert last.base.position.x > 1.0, last.base.position
