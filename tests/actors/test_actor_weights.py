"""An actor drops weights it cannot install, counts them, and keeps its policy; it builds its
envs from the env the learner's weights carry, and refuses flags that contradict it."""
from __future__ import annotations

import logging

from minesar.wire.frame import rewrite
import torch

import dataclasses

import pytest

from actors.actor import Actor, ActorOptions, EnvConflict
from minesar.sim.env_config import EnvConfig
from minesar.sim.layout import load_layout
from learner.config import default_config
from learner.ppo import AgentTrainer
from minesar.wire.policy_state import to_wire
from minesar.wire import encode_weights
from minesar.wire import messages as M

torch.set_num_threads(1)


class FakeCollector:
    """Records what the actor installs (the real Collector steps envs; not needed here)."""

    built: list = []

    def __init__(self, env_config=None) -> None:
        self.env_config = env_config
        self.stage = 1
        self.installed: list[int] = []
        FakeCollector.built.append(self)

    def set_weights(self, states, version, stage):
        self.installed.append(version)
        self.stage = stage


def weights(version: int, hidden: int = 16, env=None, pace=None) -> bytes:
    cfg = default_config()
    agents = {}
    for a in ("uav", "ugv"):
        ac = cfg.agents[a]
        ac.hidden_units = hidden
        ac.curiosity_enabled = False
        agents[a] = to_wire(AgentTrainer(a, ac, cfg).policy_state(1))
    return encode_weights("t", version, 1, agents, env=env, pace=pace)


def poison(data: bytes, fn) -> bytes:
    return rewrite(data, fn)  # framed again with a valid CRC: refused for its content


def test_bad_weights_are_dropped_counted_and_the_policy_kept(caplog):
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]), make_collector=FakeCollector)
    actor._pending = weights(3)
    assert actor._adopt() and actor.col.installed == [3]
    col = actor.col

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
            assert not actor._adopt()
    assert actor.bad_weights == 4 and col.installed == [3] and actor.version == 3
    assert actor.bad_weights_by_reason == {"shape": 1, "missing_tensor": 1, "architecture": 1, "header": 1}
    assert "keeping policy version 3" in caplog.text
    actor._pending = weights(5)
    assert actor._adopt() and col.installed == [3, 5] and actor.col is col


def test_weights_the_wire_passes_but_the_policy_refuses_are_dropped(monkeypatch):
    """Defence in depth: should the wire's layout ever drift from the network, the actor
    still survives (the 'install' reason) and installs nothing of the message."""
    monkeypatch.setattr(M, "check_net_tensors", lambda *a, **k: None)
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]), make_collector=FakeCollector)

    def wrong_shape(o):
        a = o["agents"]["ugv"]["net"]["value_head.weight"]
        a["shape"] = [a["shape"][1], a["shape"][0]]
    actor._pending = poison(weights(1), wrong_shape)
    assert not actor._adopt()
    assert actor.bad_weights_by_reason == {"install": 1} and actor.col is None


# ---------------------------------------------------------------------------- the env travels
def jitter_env(**kw) -> EnvConfig:
    return EnvConfig.from_dict({"layout": "original", "randomize": "obstacles",
                                "ranges": {"pillars": [3, 8]}, **kw})


def test_the_actor_builds_its_envs_from_the_learners_env_including_the_layout_geometry():
    """A remote actor has no layout file: the layout's geometry comes in the message."""
    custom = dataclasses.replace(load_layout("original"), name="site-b", tunnel_width=9.5)
    env = EnvConfig(layout="/learner/only/site-b.yaml", randomize="obstacles",
                    layout_spec=custom.to_dict()).validate()
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]), make_collector=FakeCollector)
    actor._pending = weights(1, env=env.to_wire())
    assert actor._adopt()
    got = actor.col.env_config
    assert got == env and got.randomize == "obstacles"
    assert got.load_layout().tunnel_width == 9.5  # built from the travelled spec, no file needed


def test_the_real_collector_steps_the_travelled_env():
    from minesar.collector import Collector
    col = Collector(EnvConfig.from_wire(jitter_env().to_wire()), num_envs=2, stage=1, seed=4)
    assert all(e.randomize_obstacles == {"pillars": (3, 8)} for e in col.envs)


def test_env_flags_that_contradict_the_learner_are_refused_with_the_difference_named():
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[], env_flags={"randomize": "none"}),
                  make_collector=FakeCollector)
    actor._pending = weights(1, env=jitter_env().to_wire())
    with pytest.raises(EnvConflict, match=r"randomize='none' \(the learner's run: 'obstacles'\)"):
        actor._adopt()
    assert actor.col is None and actor.version == -1


def test_env_flags_that_agree_with_the_learner_are_accepted():
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[],
                               env_flags={"layout": "original", "randomize": "obstacles"}),
                  make_collector=FakeCollector)
    actor._pending = weights(1, env=jitter_env().to_wire())
    assert actor._adopt() and actor.col.env_config.randomize == "obstacles"


def test_a_new_env_from_the_learner_rebuilds_the_envs_and_an_invalid_one_is_dropped():
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]), make_collector=FakeCollector)
    actor._pending = weights(1, env=jitter_env().to_wire())
    assert actor._adopt()
    first = actor.col
    actor._pending = weights(2, env=EnvConfig(layout="complex").validate().to_wire())
    assert actor._adopt() and actor.col is not first and actor.col.env_config.layout == "complex"
    bad = {**jitter_env().to_wire(), "randomize": "teleport"}
    actor._pending = weights(3, env=bad)
    assert not actor._adopt()
    assert actor.bad_weights_by_reason == {"env": 1} and actor.version == 2


def test_a_learner_that_sends_no_env_leaves_the_actor_flags_in_charge():
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[], env_flags={"layout": "complex"}),
                  make_collector=FakeCollector)
    actor._pending = weights(1, env=None)
    assert actor._adopt() and actor.col.env_config.layout == "complex"


def test_the_actor_paces_by_the_learners_ask_unless_its_command_line_fixed_a_budget():
    # two actors on this machine share the learner's 15360 (1.5 x a 10240 buffer); a fixed
    # 6144 below one buffer made every update wait out the actors' patience
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[], envs=4, horizon=64, fleet_actors=2),
                  make_collector=FakeCollector)
    assert actor.pacer.budget == 3072             # before any weights: the paper's 6144, shared
    actor._pending = weights(1, pace=15360)
    assert actor._adopt() and actor.pacer.budget == 7680
    actor._pending = weights(2)                   # a learner that sends no pace: the budget stays
    assert actor._adopt() and actor.pacer.budget == 7680
    fixed = Actor(ActorOptions(actor_id="a-1", run_id="t", connect=[], steps_per_version=2048),
                  make_collector=FakeCollector)
    fixed._pending = weights(1, pace=15360)
    assert fixed._adopt() and fixed.pacer.budget == 2048


def test_the_learner_asks_for_one_and_a_half_of_its_largest_buffer():
    from learner.service import LearnerService
    cfg = default_config()
    assert LearnerService.fleet_pace(cfg) == 6144
    cfg.agents["ugv"].buffer_size = 10240
    assert LearnerService.fleet_pace(cfg) == 15360


def test_weights_whose_width_is_not_the_travelled_envs_are_dropped():
    """A one-frame policy in a message whose env stacks the UAV's frames (or the other way
    round) would take the wrong observation: the actor drops it ('install') and builds nothing."""
    actor = Actor(ActorOptions(actor_id="a-0", run_id="t", connect=[]), make_collector=FakeCollector)
    actor._pending = weights(1, env=jitter_env(uav_history_steps=[0, 10]).to_wire())
    assert not actor._adopt()
    assert actor.bad_weights_by_reason == {"install": 1} and actor.col is None


def test_a_stacked_run_s_weights_install_into_a_collector_of_its_env():
    from minesar.collector import Collector
    env = jitter_env(uav_history_steps=[0, 4])
    cfg = default_config()
    cfg.env = env
    states = {}
    for a in ("uav", "ugv"):
        ac = cfg.agents[a]
        ac.hidden_units, ac.curiosity_enabled = 16, False
        states[a] = AgentTrainer(a, ac, cfg).policy_state(1)
    assert states["uav"]["obs_dim"] == 2 * 34 and states["ugv"]["obs_dim"] == 34
    col = Collector(EnvConfig.from_wire(env.to_wire()), num_envs=2, stage=1, seed=4)
    col.set_weights(states, 1, 1)
    segs, _ = col.collect(8)
    assert {s.obs.shape[1] for s in segs if s.agent == "uav"} == {68}
    one_frame = Collector(jitter_env(), num_envs=1, stage=1, seed=4)
    with pytest.raises(ValueError, match="takes 68 observation values, this env .* observes 34"):
        one_frame.set_weights(states, 1, 1)
