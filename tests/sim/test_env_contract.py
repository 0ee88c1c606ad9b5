"""minesar.sim.env's contract, field by field: spaces, reset state, the autopilot-level
inputs of step_commands (HOLD, velocity and rate/thrust setpoints), step taking exactly its
action spaces, the SI sensor readings, collision and arrival thresholds, return bookkeeping
and every refusal. Written to kill mutants (scripts/mutation.sh env)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from minesar.mavlink.commands import CommandScales, RateThrustCommand, action_to_command, command_to_action
from minesar.sim import make_env
from minesar.sim.env import HOLD, MineEnv, _table_index
from minesar.sim.spec import OBS_SLICES, UGV_ACTIONS, UGV_NUM_ACTIONS
from minesar.sim.ugv import UGVState, UGVVelocity, ugv_move

BIG = 1e4
HOVER = command_to_action(RateThrustCommand(0.0, 0.0, 0.0, CommandScales().hover_thrust), CommandScales())


def env2(seed: int = 0, **kw) -> MineEnv:
    env = make_env("original", stage=2, **kw)
    env.reset(seed=seed)
    return env


# ------------------------------------------------------------------ spaces
@pytest.mark.parametrize("agent,bounds", [
    ("uav", {"forward_ranges": (0, 1), "down_ranges": (0, 1), "down_victim": (0, 1), "position": (-BIG, BIG),
             "quaternion": (-1, 1), "prev_action": (-1, 1)}),
    ("ugv", {"ranges": (0, 1), "uav_rel": (-BIG, BIG), "uav_bearing": (-1, 1), "position": (-BIG, BIG),
             "heading": (-1, 1), "prev_action": (0, 1)}),
])
def test_observation_space_bounds_per_field(agent, bounds):
    space = make_env("original").observation_space(agent)
    assert space.dtype == np.float32 and space.low.dtype == np.float32 and space.high.dtype == np.float32
    assert set(bounds) == set(OBS_SLICES[agent])
    for name, (lo, hi) in bounds.items():
        s = OBS_SLICES[agent][name]
        assert np.all(space.low[s] == lo) and np.all(space.high[s] == hi), name


def test_action_spaces():
    env = make_env("original")
    a = env.action_space("uav")
    assert a.shape == (4,) and a.dtype == np.float32 and np.all(a.low == -1) and np.all(a.high == 1)
    assert env.action_space("ugv").n == UGV_NUM_ACTIONS


def test_observations_stay_in_their_spaces():
    env = env2(3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        if not env.agents:
            break
        obs, *_ = env.step({a: (rng.uniform(-1, 1, 4) if a == "uav" else int(rng.integers(8))) for a in env.agents})
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), a


# ------------------------------------------------------------------ reset
def test_reset_state():
    env = make_env("original", stage=2)
    obs, info = env.reset(seed=5)
    assert env.returns == {"uav": 0.0, "ugv": 0.0}
    assert env.outcome == {a: {"arrived": False, "collided": False, "timeout": False} for a in ("uav", "ugv")}
    assert env.uav_done is False and env.ugv_done is False and env.t == 0
    assert env.uav_prev_action.dtype == np.float32 and np.all(env.uav_prev_action == 0)
    assert env.ugv_prev_action == -1
    assert env._last_cmd == RateThrustCommand(0.0, 0.0, 0.0, env.command_scales.hover_thrust)
    L = env.layout
    assert env.d_cross == pytest.approx(math.hypot(env.victim[0] - L.x_cross, env.victim[1]))
    assert env._uav_d == pytest.approx(math.hypot(env.uav.x - env.victim[0], env.uav.y - env.victim[1]))
    assert env._ugv_d == pytest.approx(math.hypot(env.ugv.x - env.victim[0], env.ugv.y - env.victim[1]))
    assert set(obs) == {"uav", "ugv"} and obs["uav"].shape == (34,)
    assert np.all(obs["ugv"][OBS_SLICES["ugv"]["prev_action"]] == 0)  # one-hot of "no action yet"
    assert info["uav"]["episode_return"] == 0.0 and info["uav"]["t"] == 0
    env1 = make_env("original", stage=1)
    env1.reset(seed=5)
    assert env1.ugv_done is True and env1.agents == ["uav"]


def test_start_jitter_is_symmetric_around_the_layout_start():
    env = make_env("original", stage=2)
    L = env.layout
    j = L.start_jitter
    assert j > 0
    pts = []
    for seed in range(60):
        env.reset(seed=seed)
        pts.append((env.uav.x - L.uav_start[0], env.uav.y - L.uav_start[1],
                    env.ugv.x - L.ugv_start[0], env.ugv.y - L.ugv_start[1]))
    p = np.array(pts)
    assert np.all(np.abs(p) <= j + 1e-9)
    assert np.all(p.min(axis=0) < -j / 3) and np.all(p.max(axis=0) > j / 3)   # both sides, every axis


def test_victim_branch_option():
    env = make_env("original", stage=2)
    for b in (0, 1):
        env.reset(seed=1, options={"victim_branch": b})
        assert env.victim_branch == b and env.victim == env.world.place_victim(b)
    assert env.victim != env.world.place_victim(0)
    seen = set()
    for s in range(20):
        env.reset(seed=s)
        seen.add(env.victim_branch)
    assert seen == {0, 1}
    with pytest.raises(ValueError, match="victim_branch: must be 0 or 1, got 2"):
        env.reset(seed=1, options={"victim_branch": 2})


def test_same_seed_same_episode_other_seed_other():
    a, b, c = env2(7), env2(7), env2(8)
    assert np.array_equal(a.state(), b.state()) and not np.array_equal(a.state(), c.state())


def test_randomized_layouts_differ_per_episode_and_keep_the_base():
    env = make_env("original", stage=2, randomize_layout=True)
    widths = set()
    for s in range(6):
        env.reset(seed=s)
        widths.add(round(env.layout.tunnel_width, 6))
        assert env.layout.branch_width == env.base_layout.branch_width
    assert len(widths) == 6


# ------------------------------------------------------------------ autopilot-level inputs
def test_hold_freezes_both_vehicles():
    env = env2(2)
    env.step({"uav": np.array([0.5, 0.3, 0.2, 0.4], np.float32), "ugv": 4})   # get both moving
    u0, g0 = (env.uav.x, env.uav.y, env.uav.altitude), (env.ugv.x, env.ugv.y)
    assert env.ugv.speed != 0.0
    env.step_commands({"uav": HOLD, "ugv": HOLD})
    assert (env.uav.x, env.uav.y, env.uav.altitude) == u0 and (env.ugv.x, env.ugv.y) == g0
    assert (env.uav.vx, env.uav.vy, env.uav.vz, env.uav.p, env.uav.q, env.uav.r) == (0.0,) * 6
    assert env.ugv.speed == 0.0
    assert env.agents == ["uav", "ugv"]   # holding is neither a collision nor an arrival


def test_ugv_velocity_setpoint_drives_like_the_table():
    env, ref = env2(4), env2(4)
    i = 4                                  # 3 m/s straight on
    speed, turn = UGV_ACTIONS[i]
    v = UGVVelocity(speed * env.ugv_params.speed_scale, turn * env.ugv_params.turn_rate)
    env.step_commands({"uav": HOLD, "ugv": v})
    ref.step({"uav": HOVER, "ugv": i})  # the UAV hovers there: only the UGV is compared
    assert (env.ugv.x, env.ugv.y, env.ugv.yaw) == pytest.approx((ref.ugv.x, ref.ugv.y, ref.ugv.yaw))
    assert env.ugv_prev_action == i == _table_index(v, env.ugv_params)
    s = UGVState(0.0, 0.0)
    ugv_move(s, 1.0, 0.0, 0.5)
    assert (s.x, s.y) == pytest.approx((0.5, 0.0))
    odd = UGVVelocity(0.37, 0.01)                      # not a Table I action
    env.step_commands({"uav": HOLD, "ugv": odd})
    assert env.ugv_prev_action == -1 == _table_index(odd, env.ugv_params)


def test_rate_thrust_command_sets_prev_action():
    env = env2(4)
    cmd = RateThrustCommand(0.1, -0.2, 0.05, env.command_scales.hover_thrust)
    env.step_commands({"uav": cmd, "ugv": HOLD})
    assert np.allclose(env.uav_prev_action, command_to_action(cmd, env.command_scales))
    assert env._last_cmd == cmd
    act = np.array([0.1, 0.2, -0.3, 0.25], np.float32)
    env.step({"uav": act, "ugv": 0})
    assert env.uav_prev_action.dtype == np.float32 and np.allclose(env.uav_prev_action, act, atol=1e-6)


# ------------------------------------------------------------------ thresholds and bookkeeping
def test_ceiling_is_a_collision():
    env = env2(1)
    for _ in range(300):
        obs, rew, term, trunc, info = env.step_commands({"uav": RateThrustCommand(0, 0, 0, 1.0), "ugv": HOLD})
        if term["uav"]:
            break
    u, P = env.uav, env.uav_params
    assert env.outcome["uav"]["collided"] and u.altitude + P.half_height >= env.layout.tunnel_height - 1e-6
    assert u.altitude - P.half_height > 0.1      # it was the ceiling, not the floor


def test_floor_contact_counts_at_zero_clearance():
    env = env2(1)
    env.uav.z = -(env.uav_params.half_height + 1e-3)        # just above the floor (z is down), falling
    env.uav.vz = 0.0
    obs, rew, term, trunc, info = env.step_commands({"uav": RateThrustCommand(0, 0, 0, 0.0), "ugv": HOLD})
    assert env.outcome["uav"]["collided"] and term["uav"] and rew["uav"] < -6000


def test_arrival_is_strictly_inside_theta_1():
    for inside, expect in ((0.999, True), (1.0005, False)):
        env = env2(2)
        vx, vy = env.victim
        r = env.layout.theta_1 * inside
        env.uav.x, env.uav.y = vx - r, vy
        obs, rew, term, trunc, info = env.step_commands({"uav": HOLD, "ugv": HOLD})
        assert env.outcome["uav"]["arrived"] is expect and term["uav"] is expect
        if expect:
            assert rew["uav"] > 6000 and env.agents == ["ugv"]


def test_arrived_uav_holds_still_over_the_victim():
    env = env2(2)
    vx, vy = env.victim
    env.uav.x, env.uav.y = vx - 0.5 * env.layout.theta_1, vy
    env.step_commands({"uav": action_to_command([0.0, 0.5, 0.0, 0.6], env.command_scales), "ugv": HOLD})
    assert env.outcome["uav"]["arrived"] and (env.uav.vx, env.uav.vy, env.uav.vz) == (0.0, 0.0, 0.0)


def test_returns_are_the_sum_of_rewards_and_infos_follow():
    env = env2(6)
    total = {"uav": 0.0, "ugv": 0.0}
    rng = np.random.default_rng(1)
    for _ in range(25):
        if not env.agents:
            break
        obs, rew, term, trunc, info = env.step({a: (HOVER + rng.normal(0, 0.05, 4) if a == "uav"
                                                     else int(rng.integers(8))) for a in env.agents})
        for a, r in rew.items():
            total[a] += r
            assert info[a]["episode_return"] == pytest.approx(total[a]) and info[a]["t"] == env.t
    assert env.returns == pytest.approx(total) and total["uav"] != 0.0 and total["ugv"] != 0.0


def test_ugv_reward_sees_its_distance_to_the_uav():
    """r_distance (5 a step within theta_2 of the UAV) needs the planar UAV-UGV distance."""
    near, far = env2(3), env2(3)
    for env, dx in ((near, 0.3), (far, 0.0)):
        env.uav.x, env.uav.y = env.ugv.x + dx, env.ugv.y + 0.2   # the UAV just ahead (no follow penalty)
        if env is far:
            env.uav.x, env.uav.y = env.ugv.x + env.layout.theta_2 + 1.0, env.ugv.y
    r_near = near.step_commands({"uav": HOLD, "ugv": HOLD})[1]["ugv"]
    r_far = far.step_commands({"uav": HOLD, "ugv": HOLD})[1]["ugv"]
    assert r_near - r_far == pytest.approx(near.rewards.ugv_distance)


# ------------------------------------------------------------------ refusals
@pytest.mark.parametrize("actions,match", [
    ([1, 2], "actions: expected a dict keyed by agent, got list"),
    ({"uav": HOVER, "ugv": 0, "tank": 1}, "unknown agent 'tank'"),
    ({"uav": HOVER}, r"actions\['ugv'\]: missing for an active agent"),
    ({"uav": np.zeros(3), "ugv": 0}, r"actions\['uav'\]: expected shape \(4,\), got \(3,\)"),
    ({"uav": np.array([0, np.nan, 0, 0]), "ugv": 0}, r"actions\['uav'\]: non-finite values"),
    ({"uav": HOVER, "ugv": 8}, r"actions\['ugv'\]: 8 is outside 0..7"),
    ({"uav": HOVER, "ugv": -1}, r"actions\['ugv'\]: -1 is outside 0..7"),
    ({"uav": HOVER, "ugv": 2.5}, r"actions\['ugv'\]: expected one integer in 0..7, got 2.5"),
    ({"uav": HOVER, "ugv": np.array([1, 2])}, r"expected one integer in 0..7"),
    # autopilot commands are world commands, not actions: step takes only its action spaces
    ({"uav": HOLD, "ugv": 0}, r"actions\['uav'\]: HOLD is an autopilot command, not in the action space Box.*"
                             r"step_commands"),
    ({"uav": HOVER, "ugv": HOLD}, r"actions\['ugv'\]: HOLD is an autopilot command.*Discrete\(8\)"),
    ({"uav": RateThrustCommand(0, 0, 0, 0.5), "ugv": 0}, r"actions\['uav'\]: RateThrustCommand.*autopilot command"),
    ({"uav": HOVER, "ugv": UGVVelocity(1.0, 0.0)}, r"actions\['ugv'\]: UGVVelocity.*autopilot command"),
])
def test_bad_actions_are_refused_with_a_clear_message(actions, match):
    env = env2(0)
    with pytest.raises(ValueError, match=match):
        env.step(actions)


@pytest.mark.parametrize("commands,match", [
    ([HOLD], "commands: expected a dict keyed by agent, got list"),
    ({"uav": HOLD, "ugv": HOLD, "tank": HOLD}, "unknown agent 'tank'"),
    ({"uav": HOLD}, r"commands\['ugv'\]: missing for an active agent"),
    ({"uav": HOVER, "ugv": HOLD}, r"commands\['uav'\]: expected HOLD or a RateThrustCommand"),
    ({"uav": HOLD, "ugv": 3}, r"commands\['ugv'\]: expected HOLD or a UGVVelocity"),
    ({"uav": UGVVelocity(1.0, 0.0), "ugv": HOLD}, r"commands\['uav'\]: expected HOLD or a RateThrustCommand"),
    ({"uav": RateThrustCommand(0, 0, 0, 0.5), "ugv": RateThrustCommand(0, 0, 0, 0.5)},
     r"commands\['ugv'\]: expected HOLD or a UGVVelocity"),
    ({"uav": RateThrustCommand(math.nan, 0, 0, 0.5), "ugv": HOLD}, r"commands\['uav'\]: non-finite command"),
    ({"uav": RateThrustCommand(0, 0, 0, 1.5), "ugv": HOLD}, r"commands\['uav'\]: thrust 1.5 outside 0..1"),
    ({"uav": HOLD, "ugv": UGVVelocity(math.inf, 0.0)}, r"commands\['ugv'\]: non-finite velocity"),
    ({"uav": HOLD, "ugv": UGVVelocity(1.0, math.nan)}, r"commands\['ugv'\]: non-finite velocity"),
])
def test_bad_commands_are_refused_with_a_clear_message(commands, match):
    env = env2(0)
    state = env.state().copy()
    with pytest.raises(ValueError, match=match):
        env.step_commands(commands)
    assert env.t == 0 and np.array_equal(env.state(), state)  # refused before anything moved


def test_sensor_readings_are_the_observation_in_metres():
    """sensors() gives the readings the observation is built from, in metres and radians; the
    same reading twice on the nominal vehicle (no noise drawn)."""
    env = env2(3)
    env.step({"uav": np.array([0.2, 0.1, 0.3, 0.1], np.float32), "ugv": 4})
    L = env.layout
    obs_u, obs_g = env._observe("uav"), env._observe("ugv")
    u, g = env.sensors("uav"), env.sensors("ugv")
    assert u == env.sensors("uav")
    fu, fg = OBS_SLICES["uav"], OBS_SLICES["ugv"]
    assert u.forward_max_range_m == L.uav_forward_range and u.down_max_range_m == L.uav_down_range
    assert np.allclose(np.array(u.forward_ranges_m) / L.uav_forward_range, obs_u[fu["forward_ranges"]], atol=1e-6)
    assert np.allclose(np.array(u.down_ranges_m) / L.uav_down_range, obs_u[fu["down_ranges"]], atol=1e-6)
    assert np.array_equal(np.array(u.down_victim, np.float32), obs_u[fu["down_victim"]])
    assert max(u.forward_ranges_m) <= L.uav_forward_range and min(u.forward_ranges_m) < L.uav_forward_range
    assert u.position_m == (env.uav.x, env.uav.y, env.uav.z) and u.position_m[2] == -env.uav.altitude
    assert u.quaternion == (env.uav.qw, env.uav.qx, env.uav.qy, env.uav.qz)
    assert u.body_rates_rad_s == (env.uav.p, env.uav.q, env.uav.r) and u.yaw_rad == env.uav.yaw
    w, x, y, z = u.quaternion   # roll/pitch/yaw rebuild the quaternion (ZYX)
    cr, sr, cp, sp, cy, sy = (math.cos(u.roll_rad / 2), math.sin(u.roll_rad / 2), math.cos(u.pitch_rad / 2),
                              math.sin(u.pitch_rad / 2), math.cos(u.yaw_rad / 2), math.sin(u.yaw_rad / 2))
    assert (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy) == pytest.approx((w, x, y, z), abs=1e-9)
    assert u.roll_rad != 0.0 and u.pitch_rad != 0.0
    assert np.allclose(np.array(g.ranges_m) / L.ugv_lidar_range, obs_g[fg["ranges"]], atol=1e-6)
    assert g.max_range_m == L.ugv_lidar_range and g.position_m == (env.ugv.x, env.ugv.y, 0.0)
    assert g.forward_speed_m_s == env.ugv.speed > 0 and g.yaw_rad == env.ugv.yaw
    assert g.velocity_m_s == pytest.approx((env.ugv.speed * math.cos(env.ugv.yaw),
                                            env.ugv.speed * math.sin(env.ugv.yaw), 0.0))
    with pytest.raises(ValueError, match="agent: 'tank' is not one of"):
        env.sensors("tank")


def test_sensor_readings_draw_the_randomised_vehicles_noise_as_observations_do():
    """One reading = one noise draw, the same draws _observe makes: a SITL streaming sensors()
    consumes the episode's randomness exactly as the training env's observations do."""
    a, b = env2(5, vehicle_randomization={}), env2(5, vehicle_randomization={})
    for _ in range(3):
        ra, ob = a.sensors("uav"), b._observe("uav")
        assert np.allclose(np.array(ra.forward_ranges_m) / a.layout.uav_forward_range,
                           ob[OBS_SLICES["uav"]["forward_ranges"]], atol=1e-6)
    assert a.sensors("ugv") != a.sensors("ugv")  # noisy: two readings differ


def test_whole_number_floats_and_one_element_arrays_are_ugv_actions():
    for a in (3.0, np.array([3.0]), np.array([3]), np.int32(3)):
        env = env2(0)
        env.step({"uav": HOVER, "ugv": a})
        assert env.ugv_prev_action == 3, a


def test_step_after_the_end_and_bad_constructor_arguments():
    env = env2(0)
    env.max_steps = 1
    env.step_commands({"uav": HOLD, "ugv": HOLD})
    with pytest.raises(ValueError, match=r"step\(\) called on a finished episode: call reset\(\) first"):
        env.step({"uav": HOVER, "ugv": 0})
    with pytest.raises(ValueError, match=r"step_commands\(\) called on a finished episode: call reset\(\) first"):
        env.step_commands({"uav": HOLD, "ugv": HOLD})
    with pytest.raises(ValueError, match=r"render_mode: 'human' is not one of \['rgb_array'\]"):
        MineEnv("original", render_mode="human")
    with pytest.raises(ValueError, match="stage: must be 1 or 2, got 3"):
        MineEnv("original", stage=3)
    with pytest.raises(ValueError, match=r"make_env: unknown override\(s\) \['colour'\]"):
        make_env("original", colour="red")


def test_make_env_overrides():
    env = make_env("original", stage=1, shaping="literal", tunnel_width=12.0, mavlink=False)
    assert env.rewards.shaping == "literal" and env.layout.tunnel_width == 12.0 and env.use_mavlink is False
    assert env.stage == 1 and env.base_layout.tunnel_width == 12.0
    assert make_env("original").rewards.shaping == "potential" and make_env("original").use_mavlink is True


def test_start_headings_are_redrawn_only_when_asked():
    """The protocol's start_yaw_deg draws both start headings in +-range, after every other draw:
    0 (the default) leaves the worlds as they were, and the env starts the vehicles so turned."""
    from minesar.sim.layout import jitter_layout, load_layout
    base = load_layout("original")
    for seed in range(5):
        plain, turned = jitter_layout(seed, base), jitter_layout(seed, base, start_yaw_deg=30.0)
        assert plain.uav_start_yaw_deg == plain.ugv_start_yaw_deg == 0.0
        assert (turned.obstacles, turned.uav_start, turned.ugv_start, turned.victim_distance) == \
            (plain.obstacles, plain.uav_start, plain.ugv_start, plain.victim_distance)
    yaws = np.array([(L.uav_start_yaw_deg, L.ugv_start_yaw_deg)
                     for L in (jitter_layout(s, base, start_yaw_deg=30.0) for s in range(200))])
    assert np.all(np.abs(yaws) <= 30.0) and yaws.min() < -20 and yaws.max() > 20
    assert abs(np.corrcoef(yaws[:, 0], yaws[:, 1])[0, 1]) < 0.3   # drawn apart
    with pytest.raises(ValueError, match="start_yaw_deg"):
        jitter_layout(0, base, start_yaw_deg=120.0)
    env = MineEnv(layout="original", stage=2, randomize_obstacles={"start_yaw_deg": 45.0})
    env.reset(seed=3)
    L = env.layout
    assert L.uav_start_yaw_deg != 0.0
    assert math.isclose(2 * math.atan2(env.uav.qz, env.uav.qw), math.radians(L.uav_start_yaw_deg), abs_tol=1e-9)
    assert math.isclose(env.ugv.yaw, math.radians(L.ugv_start_yaw_deg), abs_tol=1e-9)


@pytest.mark.parametrize("stage, acting", [(1, ["uav"]), (2, ["uav", "ugv"])])
def test_the_env_acts_the_agents_its_stage_trains(stage, acting):
    """The learner, the actors' pacing and the SITL read `stage_agents`; the env must agree, or
    stage-1 segments would carry a UGV nobody trains."""
    from minesar.sim.spec import stage_agents
    env = make_env("original", seed=0)
    env.stage = stage
    obs, _ = env.reset(seed=0)
    assert list(stage_agents(stage)) == acting == env.agents == list(obs)


def test_stage_agents_refuses_a_stage_the_paper_does_not_have():
    from minesar.sim.spec import stage_agents
    with pytest.raises(ValueError, match="stage: must be 1 or 2"):
        stage_agents(3)
