"""Zenoh security settings from files, shared by the learner and the actors.

- ``--auth FILE`` on the learner: a zenoh usrpwd dictionary, one ``user:password`` line per
  actor it accepts. On an actor: one ``user:password`` line, its own credentials.
- ``--tls FILE`` (both): YAML with ``root_ca`` (verifies the other side), ``cert`` and ``key``
  (this node's), and ``mtls: true`` to make the learner require client certificates.
  Endpoints then use ``tls/HOST:PORT``.
A bad or missing file stops the process before it starts, naming the file.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from minesar.wire.session import ZenohConfig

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


def zenoh_config(*, listen: list[str] | None = None, connect: list[str] | None = None,
                 auth_dictionary: str | None = None, auth_credentials: str | None = None,
                 tls: str | None = None) -> ZenohConfig:
    kw = read_tls_file(tls) if tls else {}
    zc = ZenohConfig(mode="peer", listen=list(listen or []), connect=list(connect or []),
                     auth_dictionary_file=auth_dictionary, auth_credentials_file=auth_credentials, **kw)
    zc.settings()  # validates: missing files, half-given credentials or TLS pairs
    return zc
