"""Access control end to end: TLS, user/password authentication and role rules on a real router.

A test PKI is made with the openssl CLI for each module run (a CA, the router's certificate, a
client certificate, and a rogue CA). The router (in-process, tls/127.0.0.1 on a free port) uses
server/security.py: users ``svc`` (service role), ``alice`` (commander), ``bob`` (observer) and
``carol`` (authenticated, in no role). The service joins it as a peer over TLS as ``svc``, with the
walking stream on; clients connect as themselves.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from conftest import free_port
from helpers import Collector, wait_until
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.security import AccessPolicy, SecurityOptions, TlsOptions, write_users_file
from wbik.server.stream import StreamOptions
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2

from wbik_client.client import ServiceUnavailable, WbikClient
from wbik_client.protocol import client_config

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None,
                                reason="needs the openssl CLI to make test certificates")

PASSWORDS = {"svc": "svc-pw", "alice": "alice-pw", "bob": "bob-pw", "carol": "carol-pw"}
POLICY = AccessPolicy(services=["svc"], commanders=["alice"], observers=["bob"])


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def make_pki(d: Path) -> dict[str, str]:
    """CA, rogue CA, router certificate (SAN 127.0.0.1, localhost), client certificate; returns paths."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "ext.cnf").write_text(
        "[leaf]\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n"
        "extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for ca in ("ca", "rogue"):
        _openssl("req", "-x509", *ec, "-keyout", f"{ca}.key", "-out",
                 f"{ca}.pem", "-days", "2", "-subj", f"/CN=wbik test {ca}",
                 "-addext", "basicConstraints=critical,CA:TRUE", "-addext",
                 "keyUsage=critical,keyCertSign,cRLSign", cwd=d)
    for leaf, ca in (("router", "ca"), ("client", "ca"), ("rogue-client", "rogue")):
        _openssl("req", *ec, "-keyout", f"{leaf}.key", "-out", f"{leaf}.csr", "-subj", f"/CN={leaf}", cwd=d)
        _openssl("x509", "-req", "-in", f"{leaf}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
                 "-out", f"{leaf}.pem", "-days", "2", "-extfile", "ext.cnf", "-extensions", "leaf", cwd=d)
    return {k: str(d / k) for k in ("ca.pem", "rogue.pem", "router.pem", "router.key", "client.pem",
                                    "client.key", "rogue-client.pem", "rogue-client.key")}


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture(scope="module")
def secure_router(pki, tmp_path_factory):
    users = write_users_file(tmp_path_factory.mktemp("users") / "users.txt", PASSWORDS)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    sec = SecurityOptions(tls=TlsOptions(ca=pki["ca.pem"], cert=pki["router.pem"], key=pki["router.key"]),
                          users_file=str(users), access=POLICY)
    session = zenoh.open(ZenohOptions(mode="router", listen=[endpoint], security=sec).to_config())
    yield endpoint
    session.close()


@pytest.fixture(scope="module")
def secure_service(secure_router, pki, tmp_path_factory):
    log = tmp_path_factory.mktemp("seclog") / "service.mcap"
    sec = SecurityOptions(tls=TlsOptions(ca=pki["ca.pem"]), user="svc", password=PASSWORDS["svc"])
    opts = AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[secure_router],
                                                      listen=["tcp/127.0.0.1:0"], security=sec),
                      log_path=str(log), log_visuals=False, stream=StreamOptions(rate=100.0, cmd_timeout=5.0))
    app = ServiceApp(opts)
    yield app
    app.close()


def _open(endpoint, pki, user=None, ca="ca.pem"):
    tls_ca = pki[ca] if endpoint.startswith("tls/") else None
    return zenoh.open(client_config([endpoint], user=user,
                                    password=PASSWORDS.get(user) if user else None, tls_ca=tls_ca))


def test_policy_json_round_trip(tmp_path):
    import json

    p = tmp_path / "access.json"
    p.write_text(json.dumps({"commanders": ["alice"], "observers": ["bob"], "services": ["svc"], "namespace": "go1"}))
    pol = AccessPolicy.load(p)
    block = pol.to_zenoh()
    assert block["default_permission"] == "deny" and block["enabled"] is True
    assert {s["id"]: s["usernames"] for s in block["subjects"]} == {"services": ["svc"], "commanders": ["alice"],
                                                                    "observers": ["bob"]}
    zenoh.Config().insert_json5("access_control", json.dumps(block))  # Zenoh accepts the block as it is
    with pytest.raises(ValueError):
        AccessPolicy.from_dict({"commanders": ["x"], "observers": ["x"]})
    with pytest.raises(ValueError):
        SecurityOptions(access=pol).validate()  # rules by user name need authenticated users


@pytest.mark.parametrize("case", ["anonymous", "wrong-password", "unknown-user", "plain-tcp", "rogue-ca"])
def test_unauthenticated_sessions_are_refused(secure_router, pki, case):
    port = secure_router.rsplit(":", 1)[1]
    if case == "anonymous":
        conf = client_config([secure_router], tls_ca=pki["ca.pem"])
    elif case == "wrong-password":
        conf = client_config([secure_router], user="alice", password="guess", tls_ca=pki["ca.pem"])
    elif case == "unknown-user":
        conf = client_config([secure_router], user="mallory", password="x", tls_ca=pki["ca.pem"])
    elif case == "plain-tcp":
        conf = client_config([f"tcp/127.0.0.1:{port}"], user="alice", password=PASSWORDS["alice"])
    else:  # trusts another CA: the router's certificate does not verify
        conf = client_config([secure_router], user="alice", password=PASSWORDS["alice"], tls_ca=pki["rogue.pem"])
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(conf)
    _open(secure_router, pki, "alice").close()  # while the right credentials get in


def test_roles_solve_commands_and_outputs(secure_router, secure_service, pki):
    alice, bob, carol = (_open(secure_router, pki, u) for u in ("alice", "bob", "carol"))
    try:
        # solve: the commander gets answers; the observer and the role-less user get none
        with WbikClient("go1", session=alice, timeout=3.0) as c:
            assert c.wait_for_service(10.0)
            assert c.solve(feet={"FL_foot": [0.2, 0.15, 0.0]}).request_id
        before = secure_service.service.stats.requests
        for s in (bob, carol):
            with WbikClient("go1", session=s, timeout=1.0) as c:
                with pytest.raises(ServiceUnavailable):
                    c.solve(feet={"FL_foot": [0.2, 0.15, 0.0]})
        assert secure_service.service.stats.requests == before, "a refused query reached the service"

        # outputs: commander and observer receive joints and state; the role-less user does not
        subs = {
            (u, k): Collector(s, f"wbik/go1/{k}", cls)
            for u, s in (("alice", alice), ("bob", bob), ("carol", carol))
            for k, cls in (("joints", stream_pb2.JointSetpoints), ("state", stream_pb2.RobotState))
        }
        assert wait_until(lambda: all(subs[(u, k)].count() > 5 for u in ("alice", "bob") for k in ("joints", "state")))
        assert subs[("carol", "joints")].count() == 0 and subs[("carol", "state")].count() == 0

        # commands: only the commander's reach the controller
        stream = secure_service.stream
        rejected = stream.rejected
        for seq, s in ((1001, bob), (1002, carol)):
            pub = s.declare_publisher("wbik/go1/cmd/base")
            for _ in range(20):
                pub.put(stream_pb2.BaseCommand(sequence=seq, vx=0.5).SerializeToString())
                time.sleep(0.01)
        pub = alice.declare_publisher("wbik/go1/cmd/base")
        for _ in range(20):
            pub.put(stream_pb2.BaseCommand(sequence=7, vx=0.2).SerializeToString())
            time.sleep(0.01)
        assert wait_until(lambda: (m := subs[("bob", "state")].latest()) is not None and m.command_sequence == 7)
        seqs = {m.command_sequence for m in list(subs[("bob", "state")].items)}
        assert 1001 not in seqs and 1002 not in seqs, "a refused command reached the controller"
        assert stream.rejected == rejected  # not even as a bad command: they never arrived
        # and the observer may not even send a stand command disguised as feet
        bob.declare_publisher("wbik/go1/cmd/feet").put(stream_pb2.FeetCommand(sequence=5).SerializeToString())
    finally:
        for s in (alice, bob, carol):
            s.close()
    log_path = secure_service.log_path
    secure_service.close()
    with open(log_path, "rb") as f:
        cmd_seqs = [
            m.sequence
            for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/wbik/go1/cmd/base", "/wbik/go1/cmd/feet"])
        ]
    assert cmd_seqs and set(cmd_seqs) == {7}, f"the log holds commands from refused clients: {set(cmd_seqs)}"


def test_mtls_requires_a_client_certificate(pki, tmp_path):
    users = write_users_file(tmp_path / "users.txt", PASSWORDS)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    sec = SecurityOptions(tls=TlsOptions(ca=pki["ca.pem"], cert=pki["router.pem"], key=pki["router.key"], mtls=True),
                          users_file=str(users), access=POLICY)
    router = zenoh.open(ZenohOptions(mode="router", listen=[endpoint], security=sec).to_config())
    try:
        with pytest.raises(zenoh.ZError):
            zenoh.open(client_config([endpoint], user="alice", password=PASSWORDS["alice"], tls_ca=pki["ca.pem"]))
        with pytest.raises(zenoh.ZError):
            zenoh.open(client_config([endpoint], user="alice", password=PASSWORDS["alice"],
                                     tls_ca=pki["ca.pem"], tls_cert=pki["rogue-client.pem"],
                                     tls_key=pki["rogue-client.key"]))
        ok = zenoh.open(client_config([endpoint], user="alice", password=PASSWORDS["alice"],
                                      tls_ca=pki["ca.pem"], tls_cert=pki["client.pem"], tls_key=pki["client.key"]))
        ok.close()
    finally:
        router.close()
