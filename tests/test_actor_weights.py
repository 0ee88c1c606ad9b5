"""An actor drops weights it cannot install, counts them, and keeps its policy."""
from __future__ import annotations

import logging

from minesar.wire.frame import rewrite
import torch

from actors.actor import Actor, ActorOptions
from learner.config import default_config
from learner.ppo import AgentTrainer
from minesar.weights import to_wire
from minesar.wire import encode_weights
from minesar.wire import messages as M

torch.set_num_threads(1)


class FakeCollector:
    """Records what the actor installs (the real Collector steps envs; not needed here)."""

    def __init__(self) -> None:
        self.stage = 1
        self.installed: list[int] = []

    def set_weights(self, states, version, stage):
        self.installed.append(version)
        self.stage = stage


def weights(version: int, hidden: int = 16) -> bytes:
    cfg = default_config()
    agents = {}
    for a in ("uav", "ugv"):
        ac = cfg.agents[a]
        ac.hidden_units = hidden
        ac.curiosity_enabled = False
        agents[a] = to_wire(AgentTrainer(a, ac, cfg).policy_state(1))
    return encode_weights("t", version, 1, agents)


def poison(data: bytes, fn) -> bytes:
    return rewrite(data, fn)  # framed again with a valid CRC: refused for its content


def test_bad_weights_are_dropped_counted_and_the_policy_kept(caplog):
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]))
    col = FakeCollector()
    actor._pending = weights(3)
    assert actor._adopt(col) and col.installed == [3]

    def wrong_shape(o):
        a = o["agents"]["ugv"]["net"]["trunk.body.0.weight"]
        a["shape"] = [a["shape"][1], a["shape"][0]]
    bad = [poison(weights(4), wrong_shape),
           poison(weights(4), lambda o: o["agents"]["uav"]["net"].pop("log_std")),
           poison(weights(4), lambda o: o["agents"]["uav"]["net_kwargs"].update(obs_dim=20)),
           b"\x00garbage"]
    with caplog.at_level(logging.WARNING, "minesar.actor"):
        for b in bad:
            actor._pending = b
            assert not actor._adopt(col)
    assert actor.bad_weights == 4 and col.installed == [3] and actor.version == 3
    assert actor.bad_weights_by_reason == {"shape": 1, "missing_tensor": 1, "architecture": 1, "header": 1}
    assert "keeping policy version 3" in caplog.text
    actor._pending = weights(5)
    assert actor._adopt(col) and col.installed == [3, 5]


def test_weights_the_wire_passes_but_the_policy_refuses_are_dropped(monkeypatch):
    """Defence in depth: should the wire's layout ever drift from the network, the actor
    still survives (the 'install' reason) and installs nothing of the message."""
    monkeypatch.setattr(M, "check_net_tensors", lambda *a, **k: None)
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]))
    col = FakeCollector()

    def wrong_shape(o):
        a = o["agents"]["ugv"]["net"]["value_head.weight"]
        a["shape"] = [a["shape"][1], a["shape"][0]]
    actor._pending = poison(weights(1), wrong_shape)
    assert not actor._adopt(col)
    assert actor.bad_weights_by_reason == {"install": 1} and col.installed == []
