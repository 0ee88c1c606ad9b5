"""A mirror-equivariant policy (ActorCritic(mirror=...)): in the mirrored world it does the mirror
of what it does here, through torch, the numpy acting path, the wire, the trainer and the ONNX
export alike."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from minesar.nn.fast import NumpyPolicyNet
from minesar.nn.networks import ActorCritic
from minesar.sim.mirror import mirror_maps
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.policy import Policy, make_policy_state
from minesar.sim.spec import ACTION_SPECS, OBS_DIM
from minesar.wire.messages import check_net_kwargs, net_layout

ATOL = 1e-4   # numpy's and torch's float32 sums differ in order (tests/nn/test_nn_fast.py)


def _net(agent: str, seed: int = 3, frames: int = 1, mirror: bool = True) -> ActorCritic:
    torch.manual_seed(seed)
    d = OBS_DIM[agent] * frames
    m = ActorCritic(d, ACTION_SPECS[agent], hidden=64, mirror=mirror_maps(agent, d) if mirror else None)
    with torch.no_grad():   # weights far from the init (a fresh head is ~0 and hides errors)
        for p in m.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return m


def _x(agent: str, n: int, frames: int = 1, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 1.5, (n, OBS_DIM[agent] * frames)).astype(np.float32)


@pytest.mark.parametrize("agent,frames", [("uav", 1), ("uav", 4), ("ugv", 1)])
def test_the_mirrored_observation_gets_the_mirrored_action_and_the_same_values(agent, frames):
    m = _net(agent, frames=frames)
    obs_map, act_map = m.mirror
    x = _x(agent, 32, frames)
    with torch.no_grad():
        out, out_m = m.policy_output(torch.from_numpy(x)), m.policy_output(torch.from_numpy(obs_map(x)))
        v, v_m = m.values(torch.from_numpy(x)), m.values(torch.from_numpy(obs_map(x)))
        if ACTION_SPECS[agent].is_continuous:
            a = out + 0.3
            a_m = torch.from_numpy(act_map(a.numpy()))
        else:   # action j in the mirror is action perm[j] here
            a = torch.arange(32) % ACTION_SPECS[agent].dim
            a_m = torch.tensor(act_map.perm)[a]
        lp = m.log_prob(m.dist(torch.from_numpy(x)), a)
        lp_m = m.log_prob(m.dist(torch.from_numpy(obs_map(x))), a_m)
    np.testing.assert_allclose(out_m.numpy(), act_map(out.numpy()), atol=1e-5)
    np.testing.assert_allclose(v_m.numpy(), v.numpy(), atol=1e-5)
    np.testing.assert_allclose(lp_m.numpy(), lp.numpy(), atol=1e-4)   # the mirrored action is as likely there
    # and the plain network is not equivariant: the property comes from the construction
    plain = _net(agent, frames=frames, mirror=False)
    with torch.no_grad():
        gap = plain.policy_output(torch.from_numpy(obs_map(x))).numpy() - act_map(plain.policy_output(torch.from_numpy(x)).numpy())
    assert np.abs(gap).max() > 0.1


@pytest.mark.parametrize("agent", ["uav", "ugv"])
def test_numpy_acting_path_matches_torch_and_the_policy_rebuilds_from_its_state(agent):
    m = _net(agent)
    x = _x(agent, 9)
    fast = NumpyPolicyNet({k: v.numpy() for k, v in m.state_dict().items()}, m.net_kwargs)
    assert fast.mirror == m.mirror   # rebuilt from net_kwargs.mirror, the agent's own maps
    with torch.no_grad():
        ref = m.policy_output(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(fast.head(x), ref, atol=ATOL)
    if ACTION_SPECS[agent].is_continuous:
        np.testing.assert_allclose(fast.log_std, m._log_std().detach().numpy(), atol=1e-6)
    np.testing.assert_allclose(NumpyPolicyNet.from_state(make_policy_state(agent, m, RunningMeanStd(OBS_DIM[agent])))
                               .head(x), ref, atol=ATOL)
    # the state travels as before (no new tensors); net_kwargs say "mirror" and the wire accepts it
    assert set(net_layout(agent, m.net_kwargs)) == set(m.state_dict())
    assert check_net_kwargs(agent, m.net_kwargs)["mirror"] is True
    norm = RunningMeanStd(OBS_DIM[agent])
    norm.update(_x(agent, 50, seed=7), mirror=m.mirror[0])
    pol = Policy.from_state(make_policy_state(agent, m, norm), agent)
    assert pol.model.mirror is not None
    np.testing.assert_allclose(pol.act(x, deterministic=True), Policy(agent, m, norm).act(x, deterministic=True), atol=ATOL)


def test_the_wire_refuses_a_mirror_flag_that_is_not_a_bool_and_reads_false_as_absent():
    from minesar.wire.errors import WireError
    kw = {**_net("ugv").net_kwargs, "mirror": "yes"}
    with pytest.raises(WireError, match="mirror"):
        check_net_kwargs("ugv", kw)
    plain = _net("ugv", mirror=False)
    got = check_net_kwargs("ugv", {**plain.net_kwargs, "mirror": False})
    assert got == plain.net_kwargs and ActorCritic.from_kwargs(got).mirror is None


def test_a_mirror_symmetric_normaliser_commutes_with_the_mirror():
    obs_map, _ = mirror_maps("uav", OBS_DIM["uav"])
    rng = np.random.default_rng(2)
    norm = RunningMeanStd(OBS_DIM["uav"])
    for _ in range(3):   # skewed batches: the UAV keeps to one side
        b = rng.normal(0, 1, (40, OBS_DIM["uav"])) + np.linspace(-2, 2, OBS_DIM["uav"])
        norm.update(b, mirror=obs_map)
    x = rng.normal(0, 2, (10, OBS_DIM["uav"]))
    np.testing.assert_allclose(norm.normalize(obs_map(x)), obs_map(norm.normalize(x)), atol=1e-5)
    plain = RunningMeanStd(OBS_DIM["uav"])
    plain.update(b)
    assert np.abs(plain.normalize(obs_map(x)) - obs_map(plain.normalize(x))).max() > 0.1


def test_the_trainer_keeps_a_mirrored_policy_equivariant_through_an_update():
    from learner.config import default_config
    from learner.ppo import AgentTrainer
    from minesar.segment import Segment
    cfg = default_config()
    cfg.agents["uav"].mirror_symmetric = True
    cfg.agents["uav"].buffer_size = cfg.agents["uav"].batch_size = 64
    tr = AgentTrainer("uav", cfg.agents["uav"], cfg)
    rng = np.random.default_rng(0)
    T, d = 64, OBS_DIM["uav"]
    obs = (rng.normal(0, 1, (T + 1, d)) + 1.0).astype(np.float32)   # off-centre: the stats are skewed
    seg = Segment(agent="uav", obs=obs[:-1], actions=rng.normal(0, 0.5, (T, 4)).astype(np.float32),
                  rewards=rng.normal(0, 1, T).astype(np.float32), logp=np.full(T, -4.0, np.float32),
                  terminated=np.zeros(T, bool), truncated=np.zeros(T, bool), next_obs=obs[1:],
                  policy_version=0, stage=1)
    tr.update([seg], env_steps_total=T)
    pol = Policy.from_state(tr.policy_state(1), "uav")
    obs_map, act_map = pol.model.mirror
    x = _x("uav", 16)
    np.testing.assert_allclose(pol.act(obs_map(x), deterministic=True), act_map(pol.act(x, deterministic=True)),
                               atol=ATOL)


def test_the_onnx_graph_of_a_mirrored_policy_matches_it(tmp_path):
    pytest.importorskip("onnxruntime")
    import onnxruntime as ort
    from deploy.export import export_onnx
    for agent in ("uav", "ugv"):
        m = _net(agent)
        norm = RunningMeanStd(OBS_DIM[agent])
        norm.update(_x(agent, 64, seed=5), mirror=m.mirror[0])
        pol = Policy(agent, m, norm)
        export_onnx(pol, tmp_path / f"{agent}.onnx")
        sess = ort.InferenceSession(str(tmp_path / f"{agent}.onnx"), providers=["CPUExecutionProvider"])
        x = _x(agent, 40, seed=8)
        (got,) = sess.run(["action"], {"obs": x})
        want = pol.act(x, deterministic=True)
        if agent == "uav":
            np.testing.assert_allclose(got, want, atol=ATOL)
        else:
            assert (got == want).mean() > 0.95   # ties of near-equal logits may break differently
