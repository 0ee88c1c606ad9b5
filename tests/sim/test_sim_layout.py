import math

import pytest

from minesar.sim.layout import LayoutError, generate_obstacles, load_layout, random_layout
from minesar.sim.world import MineWorld


def test_builtins_load_and_complex_matches_paper():
    orig = load_layout("original")
    cx = load_layout("complex")
    assert cx.tunnel_width == 15.0 and cx.fork_angle_deg == 40.0
    assert cx.target_angle_deg != orig.target_angle_deg
    assert {(o.x, o.y) for o in cx.obstacles} != {(o.x, o.y) for o in orig.obstacles}


@pytest.mark.parametrize("name", ["original", "complex"])
def test_victims_and_starts_are_in_free_space(name):
    lay = load_layout(name)
    w = MineWorld(lay)
    for b in (0, 1):
        vx, vy = lay.victim_position(b)
        assert w.inside(vx, vy)
        assert (vy < 0) == (b == 0)
    assert w.inside(*lay.ugv_start) and w.inside(*lay.uav_start[:2])


def test_user_yaml_file_and_overrides(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("name: mine\ntunnel_length: 40\ntunnel_width: 9\nfork_angle_deg: 50\nbranch_length: 18\n")
    lay = load_layout(p, theta_1=2.0)
    assert lay.tunnel_length == 40 and lay.theta_1 == 2.0 and lay.name == "mine"


@pytest.mark.parametrize("text,field", [
    ("tunnel_width: 1000\n", "tunnel_width"),
    ("fork_angle_deg: 5\n", "fork_angle_deg"),
    ("bogus_key: 3\n", "bogus_key"),
    ("theta_1: nan\n", "theta_1"),
    ("obstacles:\n  - {kind: boulder, x: 5, y: 0, radius: 0.5, height: 1}\n", "obstacles[0].kind"),
    ("obstacles:\n  - {kind: rock, x: 5, y: 99, radius: 0.5, height: 1}\n", "obstacles[0].y"),
    ("victim_distance: 15.8\n", "victim_distance"),
    ("uav_start: [3, 0]\n", "uav_start"),
])
def test_bad_files_are_refused_naming_the_field(tmp_path, text, field):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(LayoutError) as e:
        load_layout(p)
    assert field in str(e.value)


def test_unknown_layout_name():
    with pytest.raises(LayoutError, match="not a builtin"):
        load_layout("no-such-layout")


def test_random_layouts_are_seeded_and_valid():
    a, b, c = random_layout(5), random_layout(5), random_layout(6)
    assert a == b and a != c
    for seed in range(10):
        lay = random_layout(seed)
        w = MineWorld(lay)
        assert 7.0 <= lay.tunnel_width <= 15.0
        for o in lay.obstacles:
            assert w.inside(o.x, o.y)


def test_generator_keeps_a_passage():
    lay = load_layout("original")
    from minesar.sim.layout import ObstacleGenerator
    obs = generate_obstacles(lay, ObstacleGenerator(pillars=5, rocks=5, seed=3))
    assert len(obs) >= 6
    for i, o in enumerate(obs):
        for p in obs[i + 1:]:
            assert math.hypot(o.x - p.x, o.y - p.y) > o.radius + p.radius + 2.0


def test_branch_obstacles_stay_clear_of_walls_victims_and_each_other():
    from minesar.sim.layout import _segment_distance, jitter_layout
    base = load_layout("original")
    fork_zone = base.tunnel_length - 4.0          # the tunnel generator keeps x beyond this clear
    counts = []
    for seed in range(60):
        plain = jitter_layout(seed, base, rocks=(4, 8))
        lay = jitter_layout(seed, base, rocks=(4, 8), branch_obstacles=(1, 4))
        extra = [o for o in lay.obstacles if o not in plain.obstacles]
        # the tunnel's draws are the same worlds as without branch obstacles
        assert set(plain.obstacles) <= set(lay.obstacles)
        assert all(o.x > fork_zone for o in extra)
        counts.append(len(extra))
        w, walls = MineWorld(lay), list(zip(lay.outline(), lay.outline()[1:] + lay.outline()[:1]))
        for o in extra:
            assert w.inside(o.x, o.y)
            assert min(_segment_distance((o.x, o.y), *ab) for ab in walls) >= o.radius + 0.3
            for b in (0, 1):
                vx, vy = lay.victim_position(b)
                assert math.hypot(o.x - vx, o.y - vy) >= o.radius + lay.victim_radius + 1.2
        for i, o in enumerate(lay.obstacles):
            for p in lay.obstacles[i + 1:]:
                assert math.hypot(o.x - p.x, o.y - p.y) > o.radius + p.radius + 2.2
    assert min(counts) >= 1 and max(counts) == 4


def test_branch_obstacles_zero_leaves_the_protocol_draws_and_bad_ranges_are_refused():
    from minesar.sim.layout import jitter_layout
    for seed in range(5):
        assert jitter_layout(seed, branch_obstacles=(0, 0)) == jitter_layout(seed)
    with pytest.raises(ValueError, match="branch_obstacles"):
        jitter_layout(0, branch_obstacles=(3, 1))


def test_an_obstacle_outside_the_mine_is_refused():
    import dataclasses
    from minesar.sim.layout import Obstacle, validate
    lay = load_layout("original")
    in_branch = dataclasses.replace(lay, obstacles=(Obstacle("pillar", 37.0, 8.0, 0.5, 4.0),))
    assert validate(in_branch) is in_branch
    beyond_apex = dataclasses.replace(lay, obstacles=(Obstacle("pillar", 36.0, 0.0, 0.5, 4.0),))
    with pytest.raises(LayoutError, match=r"obstacles\[0\].*outside the mine"):
        validate(beyond_apex)
