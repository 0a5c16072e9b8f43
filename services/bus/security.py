"""Mutual TLS and access control for multi-host deployments (off by default).

The default bus is plain TCP on loopback and needs no certificate. A multi-host deployment
(deploy/README.md) gives every process a certificate made by ``deploy/make-certs.sh``, all
signed by one CA, in one folder (``BusConfig.tls_dir``, ``$LFD_TLS_DIR``)::

    ca.crt                  the CA every process trusts
    <identity>.crt/.key     one per identity: the services (CN = the service name), `lfd` for
                            the command line, `router` for every router (its SANs name the host)

With ``tls_dir`` set, Zenoh's TLS is configured with mutual authentication: a router refuses a
client without a certificate signed by the CA, and a client refuses a router whose certificate
does not name the host it dialled. The certificate's common name is the identity Zenoh's access
control matches (``cert_common_names``).

:func:`topic_acl` is the access-control block a router enforces with ``acl="topics"``: everyone
may do everything, except publish (put or delete) on the protected topics, which only their
producers in the topic table may (:data:`PROTECTED_TOPICS`: joint commands only from the
executor, stop events only from teleop, skill requests only from the planner). A certificate
whose name is not an identity of the stack gets nothing (default deny).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from schemas import topics as T
from services.bus.errors import BusError

#: topics whose publishers are restricted to their producers in the topic table
PROTECTED_TOPICS: tuple[T.Topic, ...] = (T.JOINT_COMMAND, T.TELEOP_EVENT, T.SKILL_REQUEST)
#: the identity of every router's certificate
ROUTER_IDENTITY = "router"
#: the identity of the `lfd` command line's certificate (tools that are not a service)
TOOL_IDENTITY = "lfd"
#: every Zenoh message kind an ACL rule can name (zenoh 1.x)
ACL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)


def identities() -> tuple[str, ...]:
    """Every certificate name the access control knows: the services, the command line, routers."""
    return (*(s for s in T.SERVICES if s != "router"), TOOL_IDENTITY, ROUTER_IDENTITY)


def cert_paths(tls_dir: Path, identity: str) -> tuple[Path, Path, Path]:
    """``(ca.crt, <identity>.crt, <identity>.key)`` in ``tls_dir``."""
    return tls_dir / "ca.crt", tls_dir / f"{identity}.crt", tls_dir / f"{identity}.key"


def resolve_identity(tls_dir: Path, preferred: str | None, service: str | None) -> str:
    """The identity a process presents: ``preferred`` (``BusConfig.identity``), else its service's
    name when ``tls_dir`` holds a certificate for it, else the command line's (``lfd``)."""
    if preferred:
        return preferred
    if service and (tls_dir / f"{service}.crt").exists():
        return service
    return TOOL_IDENTITY


def tls_settings(tls_dir: Path, identity: str, *, listening: bool) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` block for ``identity`` (mutual TLS, server names verified)."""
    ca, cert, key = cert_paths(tls_dir, identity)
    missing = [str(p) for p in (ca, cert, key) if not p.is_file()]
    if missing:
        raise BusError(
            f"TLS: missing {', '.join(missing)} (make them with deploy/make-certs.sh, or unset LFD_TLS_DIR for plain loopback)"
        )
    out: dict[str, Any] = {
        "root_ca_certificate": str(ca),
        "enable_mtls": True,
        "connect_private_key": str(key),
        "connect_certificate": str(cert),
        "verify_name_on_connect": True,
    }
    if listening:
        out["listen_private_key"] = str(key)
        out["listen_certificate"] = str(cert)
    return out


def topic_acl() -> dict[str, Any]:
    """The ``access_control`` block of :data:`PROTECTED_TOPICS` (see the module docstring)."""
    rules: list[dict[str, Any]] = [
        {"id": "everything", "permission": "allow", "flows": ["ingress", "egress"], "messages": list(ACL_MESSAGES), "key_exprs": ["**"]}
    ]
    for topic in PROTECTED_TOPICS:
        rules.append(
            {
                "id": f"publish {topic.key}",
                "permission": "deny",
                "flows": ["ingress"],
                "messages": ["put", "delete"],
                "key_exprs": [topic.key],
            }
        )
    subjects = [{"id": name, "cert_common_names": [name]} for name in identities()]
    policies = []
    for name in identities():
        denied = [
            f"publish {t.key}" for t in PROTECTED_TOPICS if name != ROUTER_IDENTITY and name not in t.producers
        ]
        policies.append({"id": f"{name} policy", "rules": ["everything", *denied], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def acl_json5(acl: str) -> str:
    """``acl`` as a router takes it, as JSON5 text for Zenoh's ``access_control`` key:
    ``"topics"`` (:func:`topic_acl`) or the path of a file holding the block itself."""
    if acl == "topics":
        return json.dumps(topic_acl())
    path = Path(acl)
    try:
        return path.read_text()
    except OSError as exc:
        raise BusError(f"cannot read the access-control file {path}: {exc.strerror}") from None
