"""`wbik serve` as a secured embedded router, in its own process: refusals are recorded.

The service runs with TLS, a users file, an access policy and ``--acl-audit FILE``. A commander's
solve is answered and its command drives the stream; an observer's command is dropped by the
router — it never reaches the controller (the state never echoes its sequence, the MCAP log holds
none of it) — and the audit file records the refusal with the user's name and the key expression.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from conftest import free_port
from helpers import Collector, wait_until
from test_security_zenoh import PASSWORDS, _open, make_pki
from wbik.server.security import audit_line_kept, write_users_file
from wbik.v1 import stream_pb2

from wbik_client.client import ServiceUnavailable, WbikClient

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None,
                                reason="needs the openssl CLI to make test certificates")


@pytest.mark.slow
def test_serve_records_refusals(tmp_path):
    pki = make_pki(tmp_path / "pki")
    users = write_users_file(tmp_path / "users.txt", PASSWORDS)
    access = tmp_path / "access.json"
    access.write_text(json.dumps({"commanders": ["alice"], "observers": ["bob"]}))
    audit = tmp_path / "acl.log"
    endpoint = f"tls/127.0.0.1:{free_port()}"
    wbik = os.path.join(os.path.dirname(sys.executable), "wbik")
    proc = subprocess.Popen([wbik, "serve", "--listen", endpoint, "--log-dir",
                             str(tmp_path / "logs"), "--rate", "100", "--cmd-timeout", "5",
                             "--tls-ca", pki["ca.pem"], "--tls-cert", pki["router.pem"], "--tls-key", pki["router.key"],
                             "--users", str(users), "--access", str(access), "--acl-audit", str(audit)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()
        assert "serving wbik/go1/solve" in line, line
        alice = bob = None
        deadline = time.monotonic() + 10
        while alice is None and time.monotonic() < deadline:
            try:
                alice = _open(endpoint, pki, "alice")
            except Exception:
                time.sleep(0.1)
        bob = _open(endpoint, pki, "bob")
        with WbikClient("go1", session=alice, timeout=3.0) as c:
            assert c.wait_for_service(10.0)
            assert c.solve(feet={"FL_foot": [0.2, 0.15, 0.0]}).request_id
        with WbikClient("go1", session=bob, timeout=1.0) as c:
            with pytest.raises(ServiceUnavailable):
                c.solve(feet={"FL_foot": [0.2, 0.15, 0.0]})
        states = Collector(bob, "wbik/go1/state", stream_pb2.RobotState)
        assert wait_until(lambda: states.count() > 3, 10.0), "the observer receives no state"
        bob_pub = bob.declare_publisher("wbik/go1/cmd/base")
        for _ in range(10):
            bob_pub.put(stream_pb2.BaseCommand(sequence=666, vx=0.5).SerializeToString())
            time.sleep(0.02)
        alice_pub = alice.declare_publisher("wbik/go1/cmd/base")
        for _ in range(10):
            alice_pub.put(stream_pb2.BaseCommand(sequence=42, vx=0.2).SerializeToString())
            time.sleep(0.02)
        assert wait_until(lambda: states.latest().command_sequence == 42, 5.0)
        assert 666 not in {m.command_sequence for m in list(states.items)}
        alice.close()
        bob.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    text = audit.read_text()
    refused = [ln for ln in text.splitlines() if "unauthorized" in ln and "Username(bob)" in ln]
    assert any("Put (ingress) on wbik/go1/cmd/base" in ln for ln in refused), text[-3000:]
    assert any("Query (ingress) on wbik/go1/solve" in ln for ln in refused), text[-3000:]
    assert not any(
        "unauthorized to Put (ingress) on wbik/go1/cmd/base" in ln and "Username(alice)" in ln
        for ln in text.splitlines()
    )
    # refusals only: what was allowed (every message of a walk, 1.6 GB an hour) is not written
    assert not any("is authorized to" in ln for ln in text.splitlines()), text[-3000:]
    assert all(audit_line_kept(ln) for ln in text.splitlines()), text[-3000:]
    # the MCAP log of the run holds alice's commands only
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    (log,) = (tmp_path / "logs").glob("*.mcap")
    with open(log, "rb") as f:
        seqs = {
            m.sequence
            for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/wbik/go1/cmd/base"])
        }
    assert seqs == {42}, seqs
