"""Zenoh key expressions of a run, all under ``minesar/<run_id>/``.

- ``traj/<agent>/<actor_id>``  trajectories (actor -> learner)
- ``weights``                  weights (learner publisher + queryable for the latest)
- ``stats/<actor_id>``         actor status
- ``alive/<actor_id>``         liveliness tokens (membership)

Run and actor ids are one key chunk each: 1..64 of ``[A-Za-z0-9_.-]``, starting with
a letter or digit, so they can never carry ``/``, wildcards (``*``, ``**``), ``$``,
``#``, ``?``, ``@`` or whitespace.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from minesar.sim.spec import AGENTS
from minesar.wire.errors import WireError

ROOT = "minesar"
ID_MAX_LEN = 64
_ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,%d}" % (ID_MAX_LEN - 1))


def is_valid_id(s: object) -> bool:
    return isinstance(s, str) and _ID_RE.fullmatch(s) is not None


def validate_run_id(run_id: object) -> str:
    if not is_valid_id(run_id):
        raise WireError("run_id", f"invalid run id {str(run_id)[:80]!r}")
    return run_id  # type: ignore[return-value]


def validate_actor_id(actor_id: object) -> str:
    if not is_valid_id(actor_id):
        raise WireError("actor_id", f"invalid actor id {str(actor_id)[:80]!r}")
    return actor_id  # type: ignore[return-value]


def validate_agent(agent: object) -> str:
    if not isinstance(agent, str) or agent not in AGENTS:
        raise WireError("unknown_agent", f"unknown agent {str(agent)[:32]!r}")
    return agent


def run_prefix(run_id: str) -> str:
    return f"{ROOT}/{validate_run_id(run_id)}"


def traj_key(run_id: str, agent: str, actor_id: str) -> str:
    return f"{run_prefix(run_id)}/traj/{validate_agent(agent)}/{validate_actor_id(actor_id)}"


def traj_sub_key(run_id: str, agent: str | None = None) -> str:
    """Subscription key for the trajectories of one agent, or of all (``agent=None``)."""
    a = "*" if agent is None else validate_agent(agent)
    return f"{run_prefix(run_id)}/traj/{a}/*"


def weights_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/weights"


def stats_key(run_id: str, actor_id: str) -> str:
    return f"{run_prefix(run_id)}/stats/{validate_actor_id(actor_id)}"


def stats_sub_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/stats/*"


def alive_key(run_id: str, actor_id: str) -> str:
    return f"{run_prefix(run_id)}/alive/{validate_actor_id(actor_id)}"


def alive_sub_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/alive/*"


@dataclass(frozen=True)
class ParsedKey:
    run_id: str
    kind: str                  # "traj" | "weights" | "stats" | "alive"
    agent: str | None = None   # traj only
    actor_id: str | None = None


def parse_key(key: object, run_id: str | None = None) -> ParsedKey:
    """Parse a concrete key (``str`` or ``zenoh.KeyExpr``); raise `WireError` ("key",
    "run_id", "unknown_agent", "actor_id") if it is not one of this module's keys."""
    s = str(key)
    parts = s.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise WireError("key", f"not a minesar key: {s[:120]!r}")
    rid = validate_run_id(parts[1])
    if run_id is not None and rid != run_id:
        raise WireError("run_id", f"key for run {rid!r}, this is {run_id!r}")
    kind, rest = parts[2], parts[3:]
    if kind == "weights" and not rest:
        return ParsedKey(rid, kind)
    if kind == "traj" and len(rest) == 2:
        return ParsedKey(rid, kind, validate_agent(rest[0]), validate_actor_id(rest[1]))
    if kind in ("stats", "alive") and len(rest) == 1:
        return ParsedKey(rid, kind, None, validate_actor_id(rest[0]))
    raise WireError("key", f"unknown key layout: {s[:120]!r}")


def parse_traj_key(key: object, run_id: str | None = None) -> tuple[str, str]:
    """``(agent, actor_id)`` of a trajectory key."""
    p = parse_key(key, run_id)
    if p.kind != "traj":
        raise WireError("key", f"not a traj key: {str(key)[:120]!r}")
    return p.agent, p.actor_id  # type: ignore[return-value]


def parse_actor_key(key: object, run_id: str | None = None, kind: str | None = None) -> str:
    """``actor_id`` of a ``traj``/``stats``/``alive`` key (optionally of one ``kind``)."""
    p = parse_key(key, run_id)
    if p.actor_id is None or (kind is not None and p.kind != kind):
        raise WireError("key", f"no actor id in key {str(key)[:120]!r}")
    return p.actor_id
