"""Who may talk to the robot: Zenoh TLS, user/password authentication and access-control rules.

Everything here is Zenoh's own machinery, configured; wbik adds no crypto of its own.

* **TLS** (``transport/link/tls``): endpoints ``tls/<host>:<port>``. A router (or the service's
  embedded router) listens with ``listen_certificate``/``listen_private_key``; every node verifies
  the peer against ``root_ca_certificate``. With ``mtls`` the router also demands a client
  certificate signed by that CA (``enable_mtls``; the client presents ``connect_certificate`` and
  ``connect_private_key``).
* **User/password** (``transport/auth/usrpwd``): a router checks every new session against a
  dictionary file of ``user:password`` lines; a node presents its own ``user``/``password``.
  A session with a wrong password, or none, is refused when it is established: the client's
  ``zenoh.open`` fails ("Unable to connect").
* **Access control** (``access_control``): on the router, default deny, and rules by username
  (:class:`AccessPolicy`) for three roles on ``wbik/<ns>/…``:

  ======================  ==========================================================================
  role                    may
  ======================  ==========================================================================
  ``services``            everything under ``wbik/<ns>/**`` (serve solve, publish joints/state,
                          subscribe commands, liveliness) — for services joining a router as peers
  ``commanders``          query ``solve`` and ``info``, publish ``cmd/base`` and ``cmd/feet``,
                          subscribe ``joints`` and ``state``, see liveliness
  ``observers``           query ``info``, subscribe ``joints`` and ``state``, see liveliness —
                          nothing else
  anyone else             nothing (default deny)
  ======================  ==========================================================================

  Zenoh drops a denied message in the router. The application never sees it: a denied command
  never reaches the controller, a denied query gets no reply (the client's ``get`` times out).
  Zenoh reports each decision in its own log (``zenoh::net::routing::interceptor::access_control``
  at trace level, e.g. "… Username(bob) … is unauthorized to Put (ingress) on wbik/go1/cmd/base"),
  whose refusals ``wbik serve --acl-audit FILE`` writes to a file (see :func:`enable_acl_audit`).

The ACL runs in the router on its links to other nodes. The service's own session, when it *is*
the router (``wbik serve``'s default), is local and unaffected.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from wbik_client import protocol
from wbik_client.protocol import apply_credentials

_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
_LIVELINESS = ["liveliness_token", "liveliness_query", "declare_liveliness_subscriber", "reply"]
ACL_LOG_TARGET = "zenoh::net::routing::interceptor::access_control"


@dataclass
class TlsOptions:
    ca: str                        # PEM of the CA that signed the peers' certificates
    cert: str | None = None        # this node's certificate (PEM): listen side, and connect side with mTLS
    key: str | None = None         # its private key (PEM)
    mtls: bool = False             # routers: demand a client certificate signed by ``ca``

    def validate(self) -> None:
        for name in ("ca", "cert", "key"):
            path = getattr(self, name)
            if path is not None and not Path(path).is_file():
                raise ValueError(f"TLS {name} file {path!r} does not exist")
        if (self.cert is None) != (self.key is None):
            raise ValueError("TLS needs both a certificate and its private key, or neither")


@dataclass
class AccessPolicy:
    """Usernames per role; the rules cover ``wbik/<namespace>/…`` (``*``: every robot)."""

    commanders: list[str] = field(default_factory=list)
    observers: list[str] = field(default_factory=list)
    services: list[str] = field(default_factory=list)
    namespace: str = "*"

    @classmethod
    def from_dict(cls, spec: dict) -> AccessPolicy:
        unknown = set(spec) - {"commanders", "observers", "services", "namespace"}
        if unknown:
            raise ValueError(f"unknown access policy keys {sorted(unknown)}; expected commanders, "
                             "observers, services, namespace")
        out = cls(**{k: (list(v) if k != "namespace" else str(v)) for k, v in spec.items()})
        for role in ("commanders", "observers", "services"):
            names = getattr(out, role)
            if not all(isinstance(n, str) and n for n in names):
                raise ValueError(f"{role}: usernames must be non-empty strings")
        both = (set(out.commanders) | set(out.services)) & set(out.observers)
        if both:
            raise ValueError(f"{sorted(both)} listed as observers and with more rights: pick one role")
        return out

    @classmethod
    def load(cls, path: str | Path) -> AccessPolicy:
        with open(path) as f:
            return cls.from_dict(json.load(f))

    def to_zenoh(self) -> dict:
        """The ``access_control`` block of a Zenoh config.

        Besides the messages themselves, a role needs the declarations Zenoh routes for them: a
        declared publisher sends only once the router has told it of a matching subscriber
        (``declare_subscriber``, egress, on the command keys), and a declared querier only once it
        knows a matching queryable (``declare_queryable``, egress); otherwise each drops every
        message after its first.
        """
        ns = self.namespace
        queries = [protocol.solve(ns), protocol.info(ns)]
        cmds = [protocol.cmd_base(ns), protocol.cmd_feet(ns)]
        outputs, alive = [protocol.joints(ns), protocol.state(ns)], [f"{protocol.namespace(ns)}/alive/**"]
        rules = [
            {"id": "service-all", "messages": _ALL_MESSAGES, "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": [f"{protocol.namespace(ns)}/**"]},
            {"id": "call-solve", "messages": ["query"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [protocol.solve(ns)]},
            {"id": "ask-info", "messages": ["query"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [protocol.info(ns)]},
            {"id": "replies", "messages": ["reply", "declare_queryable"],
             "flows": ["egress"], "permission": "allow", "key_exprs": queries},
            {"id": "send-commands", "messages": ["put"],
             "flows": ["ingress"], "permission": "allow", "key_exprs": cmds},
            {"id": "command-subscribers", "messages": ["declare_subscriber"],
             "flows": ["egress"], "permission": "allow", "key_exprs": cmds},
            {"id": "subscribe-outputs", "messages": ["declare_subscriber"],
             "flows": ["ingress"], "permission": "allow", "key_exprs": outputs},
            {"id": "receive-outputs", "messages": ["put"], "flows": ["egress"],
             "permission": "allow", "key_exprs": outputs},
            {"id": "see-liveliness", "messages": _LIVELINESS,
             "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": alive},
        ]
        subjects, policies = [], []
        for role, rule_ids in (
            ("services", ["service-all"]),
            ("commanders", ["call-solve", "ask-info", "replies", "send-commands", "command-subscribers",
                            "subscribe-outputs", "receive-outputs", "see-liveliness"]),
            ("observers", ["ask-info", "replies", "subscribe-outputs", "receive-outputs", "see-liveliness"]),
        ):
            names = getattr(self, role)
            if names:
                subjects.append({"id": role, "usernames": list(names)})
                policies.append({"id": role, "rules": rule_ids, "subjects": [role]})
        return {"enabled": True, "default_permission": "deny",
                "rules": rules, "subjects": subjects, "policies": policies}


@dataclass
class SecurityOptions:
    tls: TlsOptions | None = None
    user: str | None = None          # credentials this node presents when it connects
    password: str | None = None
    users_file: str | None = None    # routers: the ``user:password`` dictionary every session is checked against
    access: AccessPolicy | None = None  # routers: the access-control rules

    def validate(self) -> None:
        if self.tls is not None:
            self.tls.validate()
        if (self.user is None) != (self.password is None):
            raise ValueError("give both a user and a password, or neither")
        if self.users_file is not None and not Path(self.users_file).is_file():
            raise ValueError(f"users file {self.users_file!r} does not exist")
        if self.access is not None and self.users_file is None:
            raise ValueError("access rules name users: they need a users file (--users) to authenticate them")

    def apply(self, conf: zenoh.Config, mode: str) -> None:
        """Insert the TLS, usrpwd and access_control settings into ``conf`` (in place).

        What a connecting node presents (the CA it trusts, its certificate for mTLS, its user and
        password) is written by :func:`wbik_client.protocol.apply_credentials`, as for any client;
        a listening node adds its certificate, the mTLS demand, the users file and the ACL."""
        self.validate()
        t = self.tls
        apply_credentials(conf, user=self.user, password=self.password, tls_ca=t.ca if t else None,
                          tls_cert=t.cert if t else None, tls_key=t.key if t else None, mtls=t.mtls if t else False)
        if t is not None and t.cert is not None:
            conf.insert_json5("transport/link/tls/listen_certificate", json.dumps(t.cert))
            conf.insert_json5("transport/link/tls/listen_private_key", json.dumps(t.key))
        if self.users_file is not None:
            conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(self.users_file)))
        if self.access is not None:
            conf.insert_json5("access_control", json.dumps(self.access.to_zenoh()))


def write_users_file(path: str | Path, users: dict[str, str]) -> Path:
    """Write a usrpwd dictionary (``user:password`` per line, readable by the owner only)."""
    for u, p in users.items():
        if not u or ":" in u or "\n" in u or "\n" in p:
            raise ValueError(f"user {u!r}: no ':' or newline in a user name, no newline in a password")
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.writelines(f"{u}:{p}\n" for u, p in users.items())
    return path


_AUDIT: list[str] = []


def enable_acl_audit(path: str | Path, extra_filter: str = "error") -> None:
    """Write Zenoh's access-control refusals (and its warnings and errors) to ``path``, from now on,
    for this process and the processes it starts.

    Zenoh's Rust logger writes to the process's standard output (fd 1) and can be initialised once
    per process. Its access-control target logs every decision at trace level, the ones that allow
    as well as the ones that deny (a walking robot's authorised messages alone made 1.6 GB an
    hour). So fd 1 becomes a pipe read by a thread of this process that appends to ``path`` only
    the lines that deny ("… Username(<user>) … is unauthorized to <Message> (<flow>) on <key
    expression>") and those at WARN or ERROR; Python's ``sys.stdout`` stays on the original stream.
    The logger's filter is ``<extra_filter>,zenoh::net::routing::interceptor::access_control=trace``.
    """
    if _AUDIT:
        if _AUDIT[0] != str(path):
            raise RuntimeError(f"the ACL audit already goes to {_AUDIT[0]}")
        return
    import atexit
    import sys
    import threading

    out = os.fdopen(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600), "a", buffering=1)
    sys.stdout.flush()
    original = os.dup(1)
    r, w = os.pipe()
    os.dup2(w, 1)
    os.close(w)
    sys.stdout = os.fdopen(original, "w", buffering=1)
    reader = threading.Thread(target=_keep_refusals, args=(r, out), name="wbik-acl-audit", daemon=True)
    reader.start()
    atexit.register(_finish_audit, reader)
    os.environ["RUST_LOG"] = f"{extra_filter},{ACL_LOG_TARGET}=trace"
    os.environ.setdefault("NO_COLOR", "1")
    zenoh.init_log_from_env_or(extra_filter)
    _AUDIT.append(str(path))


def audit_line_kept(line: str) -> bool:
    """True for a line of Zenoh's log that the ACL audit keeps: a refusal, a warning, an error."""
    words = line.split(maxsplit=2)
    return "is unauthorized to" in line or (len(words) > 1 and words[1] in ("WARN", "ERROR"))


def _keep_refusals(fd: int, out) -> None:
    with os.fdopen(fd, "r", errors="replace") as lines, out:
        for line in lines:
            if audit_line_kept(line):
                out.write(line)


def _finish_audit(reader) -> None:
    """At exit: this process's end of the pipe closed (the workers', which exited first, are), the
    last lines written."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    reader.join(5.0)
