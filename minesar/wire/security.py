"""Zenoh security settings from files, shared by the learner and the actors.

- ``--auth FILE`` on the learner: a zenoh usrpwd dictionary, one ``user:password`` line per
  actor it accepts. On an actor: one ``user:password`` line, its own credentials.
- ``--tls FILE`` (both): YAML with ``root_ca`` (verifies the other side), ``cert`` and ``key``
  (this node's), and ``mtls: true`` to make the learner require client certificates.
  Endpoints then use ``tls/HOST:PORT``.
A bad or missing file stops the process before it starts, naming the file.

Authorisation (who may put on which key), from the same ``--auth`` dictionary: a learner
given one turns on Zenoh access control (``access_control`` with default ``deny``) for
every connected identity, so that

- nobody but the learner puts on ``weights`` or answers queries for it (no peer may put,
  declare a queryable or reply there);
- the user ``U`` may put only on ``minesar/<run>/traj/<agent>/U-*`` and
  ``minesar/<run>/stats/U-*``, and declare only the liveliness token ``minesar/<run>/alive/U-*``
  (its actor ids are ``U-0``, ``U-1``, ...: `actor_ids_allowed`); every other put,
  token or declaration from it is refused by Zenoh before the learner sees it;
- an actor may subscribe to and query ``weights`` (ingress), and the learner's own
  publications, replies and declarations go out to it (egress).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from minesar.wire.session import ZenohConfig, read_credentials
from minesar.wire.topics import ROOT, is_valid_id

TLS_KEYS = ("root_ca", "cert", "key", "mtls")


def read_tls_file(path: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--tls: no file {path}")
    try:
        t = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise ValueError(f"--tls {path}: not valid YAML ({e})") from e
    if not isinstance(t, dict) or set(t) - set(TLS_KEYS):
        bad = sorted(set(t) - set(TLS_KEYS)) if isinstance(t, dict) else t
        raise ValueError(f"--tls {path}: unknown keys {bad}; allowed {list(TLS_KEYS)}")
    return {"tls_root_ca": t.get("root_ca"), "tls_cert": t.get("cert"), "tls_key": t.get("key"),
            "mtls": bool(t.get("mtls", False))}


def read_dictionary_users(path: str) -> list[str]:
    """The user names of a usrpwd dictionary file (``user:password`` per line; ``#`` comments).

    Each name becomes part of key expressions (the actor ids ``USER-i``), so it must be a
    key chunk: 1..64 of ``[A-Za-z0-9_.-]``, starting with a letter or digit."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--auth: no file {path}")
    users: list[str] = []
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise ValueError(f"--auth {path}:{n}: want 'user:password'")
        if not is_valid_id(user):
            raise ValueError(f"--auth {path}:{n}: user name {user[:70]!r} must be 1..64 of [A-Za-z0-9_.-] "
                             "starting with a letter or digit (actor ids are USER-0, USER-1, ...)")
        if user in users:
            raise ValueError(f"--auth {path}:{n}: user {user!r} listed twice")
        users.append(user)
    if not users:
        raise ValueError(f"--auth {path}: no 'user:password' line")
    return users


# message kinds of zenoh's ACL (zenoh 1.x)
_LEARNER_EGRESS = ["put", "delete", "reply", "declare_subscriber", "declare_queryable", "query",
                   "declare_liveliness_subscriber", "liveliness_query", "liveliness_token"]


def access_control(users: list[str]) -> dict[str, Any]:
    """The learner's Zenoh ``access_control`` config for these actor identities (see the module doc)."""
    run = f"{ROOT}/*"
    rules: list[dict[str, Any]] = [
        {"id": "actor-reads-weights", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query"], "key_exprs": [f"{run}/weights"]},
        {"id": "learner-to-actors", "permission": "allow", "flows": ["egress"],
         "messages": list(_LEARNER_EGRESS), "key_exprs": [f"{ROOT}/**"]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "actors", "usernames": list(users)}]
    policies: list[dict[str, Any]] = [{"id": "actors", "rules": ["actor-reads-weights", "learner-to-actors"],
                                       "subjects": ["actors"]}]
    for u in users:
        rules.append({"id": f"own-keys-{u}", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [f"{run}/traj/*/{u}-$*", f"{run}/stats/{u}-$*"]})
        rules.append({"id": f"own-token-{u}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["liveliness_token"], "key_exprs": [f"{run}/alive/{u}-$*"]})
        subjects.append({"id": f"user-{u}", "usernames": [u]})
        policies.append({"id": f"user-{u}", "rules": [f"own-keys-{u}", f"own-token-{u}"], "subjects": [f"user-{u}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def actor_ids_allowed(user: str, actor_ids: list[str]) -> None:
    """Raise ``ValueError`` unless every actor id is ``USER-...`` (the only keys the learner's
    access control lets ``user`` put on)."""
    bad = [a for a in actor_ids if not a.startswith(f"{user}-")]
    if bad:
        raise ValueError(f"--auth as user {user!r}: actor ids must start with '{user}-' (the learner accepts "
                         f"this user's data only on those keys), got {bad[:3]}; leave --actor-prefix out "
                         f"or make it start with {user!r}")


def credentials_user(path: str) -> str:
    """The user name in an actor's one-line credentials file."""
    return read_credentials(path)[0]


def zenoh_config(*, listen: list[str] | None = None, connect: list[str] | None = None,
                 auth_dictionary: str | None = None, auth_credentials: str | None = None,
                 tls: str | None = None, authorize: bool = True) -> ZenohConfig:
    """The session config of a learner (``listen`` + ``auth_dictionary``) or an actor
    (``connect`` + ``auth_credentials``). A learner with a dictionary also gets access
    control per user (`access_control`) unless ``authorize=False``."""
    kw = read_tls_file(tls) if tls else {}
    overrides: dict[str, Any] = {}
    if auth_dictionary and authorize:
        overrides["access_control"] = access_control(read_dictionary_users(auth_dictionary))
    zc = ZenohConfig(mode="peer", listen=list(listen or []), connect=list(connect or []),
                     auth_dictionary_file=auth_dictionary, auth_credentials_file=auth_credentials,
                     overrides=overrides, **kw)
    zc.settings()  # validates: missing files, half-given credentials or TLS pairs
    return zc
