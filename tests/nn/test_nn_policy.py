"""Policy files: round trip, acting contract, and clear errors."""
import dataclasses

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.ppo import AgentTrainer
from minesar.nn.networks import ActorCritic
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.policy import POLICY_FORMAT_VERSION, Policy, load_policy, save_policy
from minesar.nn.serialize import to_safe
from minesar.sim.spec import ACTION_SPECS, OBS_DIM

torch.set_num_threads(1)


def model_and_stats(agent: str) -> tuple[ActorCritic, RunningMeanStd]:
    torch.manual_seed(0)
    model = ActorCritic(OBS_DIM[agent], ACTION_SPECS[agent], hidden=32)
    rms = RunningMeanStd(OBS_DIM[agent])
    rms.update(np.random.default_rng(0).normal(2.0, 3.0, size=(100, OBS_DIM[agent])))
    return model, rms


@pytest.mark.parametrize("agent", ["uav", "ugv"])
def test_save_load_round_trip(tmp_path, agent):
    model, rms = model_and_stats(agent)
    path = save_policy(tmp_path / f"{agent}.pt", agent, model, rms, policy_version=7, stage=2, note="hi")
    pol = load_policy(path, agent)
    assert (pol.policy_version, pol.stage, pol.metadata) == (7, 2, {"note": "hi"})
    assert np.array_equal(pol.normalizer.mean, rms.mean)
    for k, v in model.state_dict().items():
        assert torch.equal(pol.model.state_dict()[k], v)
    obs = np.random.default_rng(1).normal(2.0, 3.0, size=(9, OBS_DIM[agent])).astype(np.float32)
    a = pol.act(obs, deterministic=True)
    with torch.no_grad():
        want, _, _ = model.act(torch.from_numpy(rms.normalize(obs)), deterministic=True)
    if agent == "uav":
        assert a.shape == (9, 4) and a.dtype == np.float32
        # small batches act through numpy (minesar.nn.fast): float32 rounding, not bits
        np.testing.assert_allclose(a, np.clip(want.numpy(), -1, 1), rtol=1e-5, atol=1e-6)
    else:
        assert a.shape == (9,) and a.dtype == np.int64
        assert np.array_equal(a, want.numpy())
    single = pol.act(obs[0], deterministic=True)
    assert single.shape == ((4,) if agent == "uav" else ())


def test_act_clips_but_act_with_logp_returns_raw_sample():
    model, rms = model_and_stats("uav")
    with torch.no_grad():
        model.log_std.fill_(1.5)  # std ~4.5: most samples fall outside [-1, 1]
    pol = Policy("uav", model, rms)
    obs = np.zeros((256, OBS_DIM["uav"]), np.float32)
    assert np.abs(pol.act(obs)).max() <= 1.0
    raw, logp = pol.act_with_logp(obs)
    assert np.abs(raw).max() > 1.0 and logp.shape == (256,) and logp.dtype == np.float32
    with torch.no_grad():
        lp, _, _ = model.evaluate(torch.from_numpy(rms.normalize(obs)), torch.from_numpy(raw))
    np.testing.assert_allclose(logp, lp.numpy(), rtol=1e-5)


def test_from_trainer_policy_state_and_in_place_reload():
    cfg = default_config()
    small = dataclasses.replace(cfg.agents["ugv"], hidden_units=32)
    tr = AgentTrainer("ugv", small, cfg)
    state = tr.policy_state(stage=2)
    assert isinstance(next(iter(state["state_dict"].values())), np.ndarray)
    pol = Policy.from_state(state, "ugv")
    assert pol.stage == 2 and pol.policy_version == 0
    state["policy_version"] = 3
    pol.load_state(state)
    assert pol.policy_version == 3


def test_errors_name_the_problem(tmp_path):
    model, rms = model_and_stats("uav")
    path = save_policy(tmp_path / "uav.pt", "uav", model, rms)
    with pytest.raises(ValueError, match=r"for agent 'uav', expected 'ugv'"):
        load_policy(path, "ugv")
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_policy(tmp_path / "nope.pt", "uav")
    raw = torch.load(path, weights_only=True)
    raw["format_version"] = POLICY_FORMAT_VERSION + 98
    torch.save(raw, tmp_path / "v99.pt")
    with pytest.raises(ValueError, match=r"v99.pt: policy format_version 99"):
        load_policy(tmp_path / "v99.pt", "uav")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a policy, missing"):
        load_policy(tmp_path / "other.pt", "uav")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="junk.pt: not a readable policy file"):
        load_policy(tmp_path / "junk.pt", "uav")
    bad = dict(raw, format_version=POLICY_FORMAT_VERSION, obs_dim=3)
    torch.save(bad, tmp_path / "dim.pt")
    with pytest.raises(ValueError, match="obs_dim 3"):
        load_policy(tmp_path / "dim.pt", "uav")
    with pytest.raises(ValueError, match="obs shape"):
        load_policy(path, "uav").act(np.zeros(5, np.float32))
    assert to_safe(np.float64(2.0)) == 2.0


@pytest.mark.parametrize("agent", ["uav", "ugv"])
@pytest.mark.parametrize("hidden,layers", [(32, 2), (7, 1), (16, 4)])
def test_wire_net_layout_is_the_network(agent, hidden, layers):
    """minesar.wire checks weights against net_layout without torch; it must be ActorCritic's."""
    from minesar.wire.messages import net_layout
    model = ActorCritic(OBS_DIM[agent], ACTION_SPECS[agent], hidden=hidden, layers=layers)
    want = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert net_layout(agent, model.net_kwargs) == want
    assert all(v.dtype == torch.float32 for v in model.state_dict().values())


def test_refused_state_dict_leaves_the_policy_untouched():
    model, rms = model_and_stats("uav")
    pol = Policy("uav", model, rms)
    before = {k: v.clone() for k, v in pol.model.state_dict().items()}
    from minesar.nn.policy import make_policy_state
    other, _ = model_and_stats("uav")
    with torch.no_grad():
        for p in other.parameters():
            p.add_(1.0)
    st = make_policy_state("uav", other, rms)
    st["state_dict"]["policy_head.weight"] = np.zeros((4, 31), np.float32)  # one wrong, the rest would fit
    with pytest.raises(ValueError, match="policy_head.weight has shape"):
        pol.load_state(st, "test")
    st = make_policy_state("uav", other, rms)
    st["state_dict"]["extra.weight"] = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match="unexpected"):
        pol.load_state(st, "test")
    st = make_policy_state("uav", other, rms)
    st["state_dict"]["log_std"] = st["state_dict"]["log_std"].astype(np.float64)
    with pytest.raises(ValueError, match="dtype"):
        pol.load_state(st, "test")
    for k, v in pol.model.state_dict().items():
        assert torch.equal(v, before[k]), k
