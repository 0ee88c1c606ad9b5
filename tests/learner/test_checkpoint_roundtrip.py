"""Checkpoints: bit-identical round trip, training continues identically, rotation."""
import dataclasses
import random

import numpy as np
import pytest
import torch

from learner.checkpoint import (CheckpointManager, load_checkpoint, make_checkpoint, restore_checkpoint,
                                save_checkpoint)
from learner.config import config_from_dict, config_to_dict, default_config
from learner.ppo import AgentTrainer
from learner.stage import StageController
from minesar.nn.policy import Policy
from minesar.segment import Segment
from minesar.sim.spec import AGENTS, OBS_DIM

torch.set_num_threads(1)


def config():
    base = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=256, batch_size=64, num_epoch=2) for a, c in base.agents.items()}
    return dataclasses.replace(base, agents=agents, seed=3)


def segments(agent, trainer, seed, n=4, t=64):
    rng = np.random.default_rng(seed)
    pol = Policy.from_state(trainer.policy_state())
    out = []
    for _ in range(n):
        obs = rng.normal(size=(t, OBS_DIM[agent])).astype(np.float32)
        a, logp = pol.act_with_logp(obs)
        out.append(Segment(agent, obs, a, logp, rng.normal(scale=100, size=t).astype(np.float32),
                           rng.random(t) < 0.1, rng.random(t) < 0.05, rng.normal(size=obs.shape).astype(np.float32)))
    return out


def build(cfg):
    return {a: AgentTrainer(a, cfg.agents[a], cfg) for a in AGENTS}, StageController(window=100, count=3)


def assert_same(x, y, where="state"):
    if isinstance(x, torch.Tensor):
        assert isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y), where
    elif isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray) and x.dtype == y.dtype and np.array_equal(x, y), where
    elif isinstance(x, dict):
        assert set(x) == set(y), where
        for k in x:
            assert_same(x[k], y[k], f"{where}.{k}")
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y), where
        for i, (a, b) in enumerate(zip(x, y)):
            assert_same(a, b, f"{where}[{i}]")
    else:
        assert x == y, where


def test_round_trip_is_bit_identical_and_training_continues(tmp_path):
    cfg = config()
    trainers, stage = build(cfg)
    for a in AGENTS:
        trainers[a].update(segments(a, trainers[a], 0), 256)
    stage.observe(150, [6000.0])
    counters = {"env_steps": {"uav": 256, "ugv": 256}, "updates": 1}
    random.seed(11), np.random.seed(11), torch.manual_seed(11)
    ckpt = make_checkpoint(trainers, stage, counters, cfg)
    path = save_checkpoint(tmp_path / "latest.pt", ckpt)

    loaded = load_checkpoint(path)
    assert_same(ckpt, loaded)  # every tensor/array bit-identical, optimiser state included
    assert loaded["trainers"]["uav"]["optimizer"]["state"], "Adam moments are saved"
    assert config_to_dict(config_from_dict(loaded["config"])) == config_to_dict(cfg)

    fresh, fresh_stage = build(cfg)
    random.seed(0), np.random.seed(0), torch.manual_seed(0)
    got = restore_checkpoint(loaded, fresh, fresh_stage)
    assert got == counters and fresh_stage.state_dict() == stage.state_dict()
    assert fresh["uav"].updates == 1 and fresh["ugv"].policy_version == 1
    after_restore = (random.random(), np.random.random(), torch.rand(1).item())
    random.seed(11), np.random.seed(11), torch.manual_seed(11)
    assert after_restore == (random.random(), np.random.random(), torch.rand(1).item())

    # the next update is identical on the original and on the restored trainers
    for a in AGENTS:
        segs = segments(a, trainers[a], 1)
        s_orig = trainers[a].update(segs, 512)
        s_rest = fresh[a].update(segs, 512)
        assert s_orig == s_rest
        assert s_rest["update"] == 2.0
        assert_same(trainers[a].state_dict(), fresh[a].state_dict(), a)


def test_manager_rotates_numbered_and_writes_latest(tmp_path):
    cfg = config()
    trainers, stage = build(cfg)
    mgr = CheckpointManager(tmp_path / "checkpoints", every=2, keep=2)
    assert mgr.load_latest() is None
    for update in range(1, 8):
        mgr.save(make_checkpoint(trainers, stage, {"updates": update}, cfg), update)
    names = sorted(p.name for p in mgr.directory.iterdir())
    assert names == ["ckpt-00000004.pt", "ckpt-00000006.pt", "latest.pt"]  # no temp files left
    assert mgr.load_latest()["counters"] == {"updates": 7}
    assert load_checkpoint(mgr.directory / "ckpt-00000006.pt")["counters"] == {"updates": 6}


def test_bad_checkpoints_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="none.pt"):
        load_checkpoint(tmp_path / "none.pt")
    torch.save({"format_version": 42}, tmp_path / "old.pt")
    with pytest.raises(ValueError, match="format_version 42"):
        load_checkpoint(tmp_path / "old.pt")
    cfg = config()
    trainers, stage = build(cfg)
    ckpt = make_checkpoint({"uav": trainers["uav"]}, stage, {}, cfg)
    with pytest.raises(ValueError, match="no trainer for \\['ugv'\\]"):
        restore_checkpoint(ckpt, trainers, stage)
    with pytest.raises(ValueError, match="for agent 'uav'"):
        trainers["ugv"].load_state_dict(trainers["uav"].state_dict())
