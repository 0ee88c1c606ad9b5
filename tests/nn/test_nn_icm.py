"""ICM: the inverse model learns a known mapping; curiosity falls on repeated transitions."""
import torch

from minesar.nn.icm import ICM
from minesar.sim.spec import ACTION_SPECS

torch.set_num_threads(1)
D = 34


def discrete_batch(n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    obs = torch.randn(n, D, generator=g)
    a = torch.randint(0, 8, (n,), generator=g)
    nxt = obs.clone()
    nxt[torch.arange(n), a] += 2.0  # action k moves feature k
    return obs, nxt, a


def test_inverse_model_learns_discrete_mapping():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    icm = ICM(D, ACTION_SPECS["ugv"], hidden=128)
    opt = torch.optim.Adam(icm.parameters(), lr=1e-3)
    for _ in range(150):
        loss, _, _ = icm.losses(*discrete_batch(128, g))
        opt.zero_grad()
        loss.backward()
        opt.step()
    obs, nxt, a = discrete_batch(512, g)
    acc = (icm.predict_action(obs, nxt) == a).float().mean().item()
    assert acc > 0.9, acc


def test_inverse_model_learns_continuous_mapping():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    icm = ICM(D, ACTION_SPECS["uav"], hidden=128)
    opt = torch.optim.Adam(icm.parameters(), lr=1e-3)

    def batch(n):
        obs = torch.randn(n, D, generator=g)
        a = torch.rand(n, 4, generator=g) * 2 - 1
        nxt = obs.clone()
        nxt[:, :4] += a
        return obs, nxt, a

    first = icm.losses(*batch(256))[2].item()
    for _ in range(150):
        loss, _, _ = icm.losses(*batch(128))
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = icm.losses(*batch(512))[2].item()
    assert last < 0.25 * first, (first, last)
    # unclipped actions are clipped before the ICM sees them
    assert torch.equal(icm.action_input(torch.tensor([[2.0, -3.0, 0.5, 1.0]])), torch.tensor([[1.0, -1.0, 0.5, 1.0]]))


def test_intrinsic_reward_falls_on_repeated_transitions_and_scales_with_strength():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(2)
    icm = ICM(D, ACTION_SPECS["ugv"], hidden=128, strength=0.05)
    obs, nxt, a = discrete_batch(64, g)
    r0 = icm.intrinsic_reward(obs, nxt, a)
    assert r0.shape == (64,) and not r0.requires_grad and torch.all(r0 >= 0)
    # reward = strength * forward error, the forward loss is its batch mean without strength
    _, fwd, _ = icm.losses(obs, nxt, a)
    assert torch.allclose(r0.mean(), 0.05 * fwd.detach(), rtol=1e-5)
    opt = torch.optim.Adam(icm.parameters(), lr=1e-3)
    for _ in range(100):
        loss, _, _ = icm.losses(obs, nxt, a)
        opt.zero_grad()
        loss.backward()
        opt.step()
    r1 = icm.intrinsic_reward(obs, nxt, a)
    assert r1.mean() < 0.3 * r0.mean(), (r0.mean(), r1.mean())


def test_loss_weights_are_ml_agents():
    torch.manual_seed(0)
    icm = ICM(D, ACTION_SPECS["ugv"], hidden=32)
    obs, nxt, a = discrete_batch(16, torch.Generator().manual_seed(3))
    total, fwd, inv = icm.losses(obs, nxt, a)
    assert torch.allclose(total, 10 * (0.2 * fwd + 0.8 * inv))


def _echo_batch(n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Transitions like the env's: s' ends with the action just taken (the prev_action field),
    the rest of s' does not depend on it."""
    from minesar.sim.spec import UAV_OBS_DIM, UAV_OBS_SLICES
    obs = torch.randn(n, UAV_OBS_DIM, generator=g)
    a = torch.rand(n, 4, generator=g) * 2 - 1
    nxt = torch.randn(n, UAV_OBS_DIM, generator=g)
    nxt[:, UAV_OBS_SLICES["prev_action"]] = a
    return obs, nxt, a


def _train_inverse(icm: ICM, steps: int = 200) -> float:
    g = torch.Generator().manual_seed(3)
    opt = torch.optim.Adam(icm.parameters(), lr=1e-3)
    for _ in range(steps):
        loss, _, inv = icm.losses(*_echo_batch(128, g))
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(icm.losses(*_echo_batch(512, g))[2])


def test_prev_action_in_s_next_hands_the_inverse_model_the_action():
    """Why curiosity_inputs exists: with the whole observation the inverse model reads a off s'
    (its loss falls to near 0 and the encoder needs nothing else); without the prev_action field it
    cannot, and its loss stays near the action's variance (1/3 for uniform [-1, 1])."""
    from learner.ppo import curiosity_input_index
    from minesar.sim.spec import UAV_OBS_DIM
    torch.manual_seed(0)
    whole = _train_inverse(ICM(UAV_OBS_DIM, ACTION_SPECS["uav"], hidden=64))
    torch.manual_seed(0)
    index = curiosity_input_index("uav", "without_prev_action")
    blind = _train_inverse(ICM(UAV_OBS_DIM, ACTION_SPECS["uav"], hidden=64, input_index=index))
    assert whole < 0.05, whole
    assert blind > 0.25, blind


def test_input_index_leaves_the_other_features_out():
    from learner.ppo import curiosity_input_index
    from minesar.sim.spec import UAV_OBS_DIM, UAV_OBS_SLICES
    index = curiosity_input_index("uav", "without_prev_action")
    pa = UAV_OBS_SLICES["prev_action"]
    assert sorted(index) == [i for i in range(UAV_OBS_DIM) if not pa.start <= i < pa.stop]
    assert curiosity_input_index("uav", "observation") is None
    icm = ICM(UAV_OBS_DIM, ACTION_SPECS["uav"], hidden=32, input_index=index)
    g = torch.Generator().manual_seed(0)
    obs, nxt, a = _echo_batch(16, g)
    before = icm.intrinsic_reward(obs, nxt, a)
    obs2, nxt2 = obs.clone(), nxt.clone()
    obs2[:, pa] += 5.0
    nxt2[:, pa] -= 5.0
    torch.testing.assert_close(icm.intrinsic_reward(obs2, nxt2, a), before)
    import pytest
    with pytest.raises(ValueError, match="distinct features"):
        ICM(UAV_OBS_DIM, ACTION_SPECS["uav"], hidden=32, input_index=[0, 0, 1])
