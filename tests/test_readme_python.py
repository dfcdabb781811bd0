"""Every Python block of the README and of docs/reference.md runs on its own, as a user pastes it into a fresh
interpreter.

Each block runs in a new process with nothing imported beforehand: a block that needs the one
before it fails here. A block that talks to a service gets a live one on a free port (the only
change made to its text: the endpoint). The plain-Zenoh client block needs generated message code
and has its own test (tests/test_readme_client.py).
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import free_port
from helpers import README, REFERENCE, USER_ENV

# the README's blocks, then the reference's (docs/reference.md): every one runs as a user pastes it
BLOCKS = [b for doc in (README, REFERENCE) for b in re.findall(r"^```python\n(.*?)^```", doc.read_text(), re.S | re.M)]
OWN_TEST = "plain_client.py"  # tests/test_readme_client.py runs it against a live service


def run(code: str, *argv: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=timeout,
                         env=USER_ENV)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_the_readme_has_the_blocks_this_file_runs():
    assert len(BLOCKS) >= 5
    assert sum(OWN_TEST in b for b in BLOCKS) == 1
    assert OWN_TEST in (README.parent / "tests" / "test_readme_client.py").read_text()


@pytest.mark.parametrize("index", [i for i, b in enumerate(BLOCKS)
                                   if OWN_TEST not in b and "WbikClient" not in b and "ServiceApp" not in b])
def test_a_block_without_transport_runs_alone(index):
    run(BLOCKS[index])


def test_the_client_block_runs_alone_against_a_service(router, service):
    (block,) = [b for b in BLOCKS if "WbikClient(\"go1\")" in b]
    code = block.replace('WbikClient("go1")', f'WbikClient("go1", connect=["{router}"])')
    assert code != block
    out = run(code)
    assert out.stdout.startswith("SOLVE_STATUS_CONVERGED ["), out.stdout


def test_the_fleet_block_serves_two_namespaces_from_one_process():
    (block,) = [b for b in BLOCKS if "ServiceApp" in b]
    out = run(block, f"tcp/127.0.0.1:{free_port()}")
    lines = out.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == ["go1-001", "go1-002"], out.stdout
    assert all(float(ln.split()[2]) < 1e-5 for ln in lines), out.stdout
