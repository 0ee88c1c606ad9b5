"""Policy states (what `minesar.nn.Policy.from_state` reads) to and from the wire's
`AgentWeights`, so learner and actors agree without either importing the other.
numpy only: no torch here."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from minesar.wire.messages import AgentWeights, ObsNorm, WeightsMessage

POLICY_FORMAT_VERSION = 1  # = minesar.nn.policy.POLICY_FORMAT_VERSION (checked by a test)


def to_wire(state: Mapping[str, Any]) -> AgentWeights:
    n = state["normalizer"]
    kw = dict(state["net_kwargs"])
    kw["norm_clip"] = float(n.get("clip", 5.0))
    return AgentWeights(net=dict(state["state_dict"]), net_kwargs=kw,
                        obs_norm=ObsNorm(np.asarray(n["mean"]), np.asarray(n["var"]), float(n["count"])))


def from_wire(agent: str, w: AgentWeights, version: int, stage: int) -> dict[str, Any]:
    kw = dict(w.net_kwargs)
    clip = float(kw.pop("norm_clip", 5.0))
    return {
        "format_version": POLICY_FORMAT_VERSION,
        "agent": agent,
        "obs_dim": int(kw["obs_dim"]),   # the wire checked it is one of the agent's allowed widths
        "action_spec": {"kind": kw.get("action_kind"), "dim": int(kw.get("action_dim", -1))},
        "net_kwargs": kw,
        "state_dict": dict(w.net),
        "normalizer": {"mean": w.obs_norm.mean, "var": w.obs_norm.var, "count": w.obs_norm.count, "clip": clip},
        "policy_version": int(version),
        "stage": int(stage),
        "metadata": {},
    }


def policies_from_message(msg: WeightsMessage) -> dict[str, dict[str, Any]]:
    return {a: from_wire(a, w, msg.version, msg.stage) for a, w in msg.agents.items()}
