import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from minesar.sim import make_env
from minesar.sim.spec import OBS_DIM


@pytest.mark.parametrize("stage", [1, 2])
def test_pettingzoo_parallel_api(stage):
    env = make_env("original", stage=stage, seed=0)
    parallel_api_test(env, num_cycles=200)


def rollout(env, seed, n=120):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = [obs["uav"].copy()]
    for _ in range(n):
        if not env.agents:
            break
        acts = {a: (rng.uniform(-0.3, 0.3, 4) if a == "uav" else int(rng.integers(8))) for a in env.agents}
        obs, rew, *_ = env.step(acts)
        trace.append(np.concatenate([obs[a] for a in sorted(obs)] + [np.array(list(rew.values()))]))
    return trace


def test_seeding_is_reproducible():
    a = rollout(make_env("original", seed=3), 3)
    b = rollout(make_env("original", seed=3), 3)
    c = rollout(make_env("original", seed=4), 4)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_victim_branch_is_random_per_reset():
    env = make_env("original", seed=0)
    branches = set()
    for _ in range(20):
        _, info = env.reset()
        branches.add(info["uav"]["victim_branch"])
    assert branches == {0, 1}


def test_spaces_match_spec():
    env = make_env("complex")
    for a in env.possible_agents:
        assert env.observation_space(a).shape == (OBS_DIM[a],)
    assert env.action_space("ugv").n == 8


@pytest.mark.parametrize("actions,msg", [
    ({"uav": [np.nan, 0, 0, 0], "ugv": 1}, "actions['uav']: non-finite"),
    ({"uav": [0, 0, 0], "ugv": 1}, "actions['uav']: expected shape"),
    ({"uav": [0, 0, 0, 0], "ugv": 9}, "actions['ugv']: 9 is outside"),
    ({"uav": [0, 0, 0, 0], "ugv": 1.5}, "actions['ugv']"),
    ({"uav": [0, 0, 0, 0], "ugv": 1, "dog": 0}, "unknown agent 'dog'"),
    ({"uav": [0, 0, 0, 0]}, "actions['ugv']: missing"),
])
def test_invalid_actions_raise_naming_the_agent(actions, msg):
    env = make_env("original", seed=0)
    env.reset(seed=0)
    with pytest.raises(ValueError) as e:
        env.step(actions)
    assert msg in str(e.value)


def test_out_of_range_actions_are_clipped():
    a, b = make_env("original", seed=0), make_env("original", seed=0)
    a.reset(seed=0)
    b.reset(seed=0)
    oa, *_ = a.step({"uav": np.array([5.0, -9.0, 3.0, 2.0]), "ugv": 1})
    ob, *_ = b.step({"uav": np.array([1.0, -1.0, 1.0, 1.0]), "ugv": 1})
    np.testing.assert_array_equal(oa["uav"], ob["uav"])


def test_stage1_only_uav_acts_and_ugv_stays():
    env = make_env("original", stage=1, seed=0)
    obs, _ = env.reset(seed=0)
    assert env.agents == ["uav"] and set(obs) == {"uav"}
    start = (env.ugv.x, env.ugv.y)
    for _ in range(30):
        if not env.agents:
            break
        env.step({"uav": np.zeros(4)})
    assert (env.ugv.x, env.ugv.y) == start


def test_collision_ends_episode_with_penalty():
    env = make_env("original", stage=1, seed=0, obstacles=[], start_jitter=0.0)
    env.reset(seed=0)
    total, done, info = 0.0, False, None
    for _ in range(200):
        obs, rew, term, trunc, info = env.step({"uav": np.array([1.0, 0.0, 0.0, 0.0])})  # roll right into the wall
        total += rew["uav"]
        if term["uav"]:
            done = True
            break
    assert done and info["uav"]["collided"] and not info["uav"]["arrived"]
    assert rew["uav"] <= -7000 + 1


def test_uav_arrival_in_stage2_holds_and_ugv_continues():
    env = make_env("original", stage=2, seed=0, start_jitter=0.0)
    env.reset(seed=0, options={"victim_branch": 1})
    vx, vy = env.victim
    cx, cy = env.layout.fork_center
    k = 1.0 / np.hypot(vx - cx, vy - cy)
    env.uav.x, env.uav.y = vx - (vx - cx) * k, vy - (vy - cy) * k  # 1 m short, towards the fork centre
    obs, rew, term, trunc, info = env.step({"uav": np.zeros(4), "ugv": 1})
    assert term["uav"] and info["uav"]["arrived"] and rew["uav"] > 7000 - 100
    assert env.agents == ["ugv"] and not trunc["ugv"]
    held = (env.uav.x, env.uav.y)
    env.step({"ugv": 1})
    assert (env.uav.x, env.uav.y) == held


def test_time_limit_truncates_with_timeout_info():
    env = make_env("original", stage=1, seed=0, time_limit_s=2.0)
    env.reset(seed=0)
    for i in range(20):
        obs, rew, term, trunc, info = env.step({"uav": np.zeros(4)})
    assert trunc["uav"] and not term["uav"] and info["uav"]["timeout"] and env.agents == []


def test_every_uav_action_goes_through_mavlink_bytes(monkeypatch):
    env = make_env("original", stage=1, seed=0)
    env.reset(seed=0)
    frames = []
    orig = env.decoder.decode

    def spy(data):
        frames.append(bytes(data))
        return orig(data)
    monkeypatch.setattr(env.decoder, "decode", spy)
    for _ in range(5):
        env.step({"uav": np.array([0.1, 0.0, 0.0, 0.0])})
    assert len(frames) == 5 and all(f[0] == 0xFD for f in frames)  # MAVLink 2 magic
    # a corrupted frame is refused by the autopilot, which holds the last setpoint
    monkeypatch.setattr(env.encoder, "encode", lambda cmd, t: b"\xfd\x00garbage")
    env.step({"uav": np.array([1.0, 1.0, 1.0, 1.0])})
    assert env.mavlink_dropped == 1
    assert env._last_cmd.roll_rate == pytest.approx(0.1 * env.command_scales.max_roll_rate, rel=1e-5)


def test_render_rgb_array():
    env = make_env("original", stage=2, seed=0, render_mode="rgb_array")
    env.reset(seed=0)
    env.step({"uav": np.zeros(4), "ugv": 1})
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and img.std() > 0


def test_make_env_refuses_unknown_override():
    with pytest.raises(ValueError, match="unknown override"):
        make_env("original", wings=3)


def test_manifest_reports_command_scales():
    m = make_env("original").manifest()
    assert m["command_scales"]["hover_thrust"] == 0.5 and m["control_hz"] == 10.0


def test_randomized_layout_changes_per_reset():
    env = make_env("original", seed=0, randomize_layout=True)
    widths = set()
    for _ in range(4):
        env.reset()
        widths.add(round(env.layout.tunnel_width, 3))
    assert len(widths) > 1


def test_ugv_collision_ends_only_its_episode():
    env = make_env("original", stage=2, seed=0, start_jitter=0.0)
    env.reset(seed=0)
    for _ in range(100):
        obs, rew, term, trunc, info = env.step({a: (np.zeros(4) if a == "uav" else 5) for a in env.agents})  # UGV: hard right
        if "ugv" in term and term["ugv"]:
            break
    assert info["ugv"]["collided"] and rew["ugv"] <= -15000 + 10
    assert env.agents == ["uav"] and not env.task_success
    env.step({"uav": np.zeros(4)})
