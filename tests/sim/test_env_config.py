"""The run's env as one typed config: validated once, recorded, carried, evaluated in."""
from __future__ import annotations

import dataclasses

import msgpack
import pytest
import yaml

from learner.__main__ import build_parser, load_run_config
from learner.config import config_from_dict, config_to_dict, load_config, save_config
from minesar.eval import legacy_env, recorded_env
from minesar.sim.env_config import EnvConfig, EnvConfigError
from minesar.sim.layout import load_layout


@pytest.mark.parametrize("bad, names", [
    ({"randomize": "teleport"}, "env.randomize"),
    ({"layot": "original"}, "env.layot: unknown key"),
    ({"layout": "nowhere.yaml"}, "env.layout"),
    ({"ranges": {"pillars": [2, 4]}}, "env.ranges: given, but env.randomize is 'none'"),
    ({"randomize": "obstacles", "ranges": {"tunnel_width": [3, 4]}}, "env.ranges.tunnel_width: unknown"),
    ({"randomize": "obstacles", "ranges": {"pillars": [6, 2]}}, "env.ranges"),
    ({"randomize": "obstacles", "ranges": {"pillars": ["a", 2]}}, "env.ranges.pillars[0]"),
    ({"randomize": "mine", "ranges": {"width": [9.0, float("nan")]}}, "not a finite number"),
    ({"stage2_ranges": {"victim_distance_jitter": 5.5}}, "env.stage2_ranges: given, but env.randomize is 'none'"),
    ({"randomize": "obstacles", "stage2_ranges": {"width": [3, 4]}}, "env.stage2_ranges.width: unknown"),
    ({"randomize": "obstacles", "stage2_ranges": {"pillars": [6, 2]}}, "env.stage2_ranges: randomize=obstacles refuses"),
    ({"randomize": "obstacles", "stage2_ranges": [1]}, "env.stage2_ranges: expected a mapping"),
    ({"randomize_vehicle": "yes"}, "env.randomize_vehicle"),
    ({"vehicle_ranges": {"mass_jitter": 0.1}}, "env.vehicle_ranges: given, but"),
    ({"randomize_vehicle": True, "vehicle_ranges": {"mass_jitter": 1.5}}, "env.vehicle_ranges"),
])
def test_a_bad_env_is_refused_naming_the_key(bad, names):
    with pytest.raises(EnvConfigError, match=names.replace("[", r"\[").replace("(", r"\(")):
        EnvConfig.from_dict(bad)


def test_the_ranges_reach_the_generator_every_episode():
    env = EnvConfig.from_dict({"randomize": "obstacles", "ranges": {"pillars": [7, 7], "rocks": [0, 0]}})
    e = env.make_env(stage=1)
    for seed in range(5):
        e.reset(seed=seed)
        kinds = [o.kind for o in e.layout.obstacles]
        assert kinds.count("rock") == 0 and 5 <= kinds.count("pillar") <= 7  # 7 asked; the gap rule may drop some
    assert EnvConfig.from_dict({"randomize": "obstacles"}).make_env(stage=1).randomize_obstacles is True


def test_a_curriculum_draws_stage_2_episodes_from_its_own_ranges_and_travels_with_the_run():
    """``stage2_ranges`` replace those keys of ``ranges`` from stage 2 on: stage-1 victims stay at
    the layout's distance, stage-2 ones spread over the wider range; both records keep it."""
    from minesar.collector import Collector
    env = EnvConfig.from_dict({"randomize": "obstacles", "ranges": {"victim_distance_jitter": 0.0, "rocks": [4, 8]},
                               "stage2_ranges": {"victim_distance_jitter": 5.5}})
    assert env.ranges_for(1) == {"victim_distance_jitter": 0.0, "rocks": [4, 8]}
    assert env.ranges_for(2) == {"victim_distance_jitter": 5.5, "rocks": [4, 8]}
    assert "from stage 2 victim_distance_jitter=5.5" in env.describe()
    assert EnvConfig.from_dict(env.to_dict()) == env                               # config.yaml, checkpoints
    assert EnvConfig.from_wire(env.to_wire()).stage2_ranges == {"victim_distance_jitter": 5.5}   # to an actor
    assert "stage2_ranges" not in EnvConfig.from_dict({"randomize": "obstacles"}).to_dict()  # old records unchanged
    base = load_layout("original").victim_distance

    def depths(e) -> set[float]:
        out = set()
        for seed in range(8):
            e.reset(seed=seed)
            out.add(round(e.layout.victim_distance, 3))
        return out
    assert depths(env.make_env(stage=1)) == {round(base, 3)}
    assert len(depths(env.make_env(stage=2))) == 8
    col = Collector(env, num_envs=2, stage=1, seed=3)        # an actor's envs follow the learner's stage
    assert {round(e.layout.victim_distance, 3) for e in col.envs} == {round(base, 3)}
    col._switch_stage(2)
    assert len({round(e.layout.victim_distance, 3) for e in col.envs}) == 2 and all(e.stage == 2 for e in col.envs)


def test_config_yaml_records_the_env_and_reads_back_equal(tmp_path):
    cfg = load_config("configs/recipe.yaml")
    assert cfg.env.randomize == "obstacles" and cfg.env.ranges == {"rocks": [4, 8]}  # the recipe: 4-8 rocks
    cfg = dataclasses.replace(cfg, env=cfg.env.replace(ranges={"pillars": [3, 8], "rocks": [2, 8]}))
    save_config(cfg, tmp_path / "config.yaml", provenance={"env": cfg.env.provenance()})
    again = load_config(tmp_path / "config.yaml")
    assert again == cfg and again.env == cfg.env
    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["env"]["ranges"]["rocks"] == [2, 8]
    assert config_from_dict(config_to_dict(cfg)) == cfg


def test_the_wire_form_carries_the_geometry_so_a_missing_file_does_not_matter(tmp_path):
    f = tmp_path / "site.yaml"
    lay = dataclasses.replace(load_layout("original"), name="site", tunnel_width=10.0)
    f.write_text(yaml.safe_dump({k: v for k, v in lay.to_dict().items() if k != "generator"}))
    env = EnvConfig(layout=str(f), randomize="obstacles").validate()
    wire = msgpack.unpackb(msgpack.packb(env.to_wire()))
    f.unlink()                                       # the actor's machine has no such file
    got = EnvConfig.from_wire(wire)
    assert got.load_layout().tunnel_width == 10.0 and got.randomize == "obstacles"


def test_learner_flags_override_the_configs_env_and_a_new_randomiser_drops_the_old_ranges(tmp_path):
    p = build_parser()
    cfg = load_run_config(p.parse_args(["--config", "configs/recipe.yaml"]))
    assert cfg.env.randomize == "obstacles"
    wide = tmp_path / "wide.yaml"
    wide.write_text("env: {randomize: obstacles, ranges: {pillars: [3, 8]}}\n")
    cfg = load_run_config(p.parse_args(["--config", str(wide)]))
    assert cfg.env.ranges == {"pillars": [3, 8]}
    cfg = load_run_config(p.parse_args(["--config", str(wide), "--randomize-mine", "--randomize-vehicle"]))
    assert cfg.env.randomize == "mine" and cfg.env.ranges == {} and cfg.env.randomize_vehicle
    cfg = load_run_config(p.parse_args(["--config", "configs/recipe.yaml", "--layout", "complex", "--no-randomize"]))
    assert cfg.env.layout == "complex" and cfg.env.randomize == "none"
    with pytest.raises(SystemExit):  # one randomisation per run
        p.parse_args(["--randomize-mine", "--randomize-obstacles"])
    with pytest.raises(ValueError, match="env.layout"):
        load_run_config(p.parse_args(["--layout", "no-such-layout"]))


def test_eval_uses_the_recorded_env_of_new_and_old_runs(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    cfg = load_config("configs/recipe.yaml")
    save_config(cfg, run / "config.yaml")
    assert recorded_env(run) == cfg.env
    for kept in ("policies", "evals/v000280"):   # the final policies, a periodic evaluation's snapshot
        (run / kept).mkdir(parents=True)
        assert recorded_env(run / kept) == cfg.env, kept
    (tmp_path / "other" / "elsewhere" / "v000280").mkdir(parents=True)
    save_config(cfg, tmp_path / "other" / "config.yaml")
    assert recorded_env(tmp_path / "other" / "elsewhere" / "v000280") is None   # two up only under evals/
    # a shipped model from before the env section: its provenance flags
    old = recorded_env("models/paper-protocol-v2")
    assert old is not None and old.layout == "original" and old.randomize == "obstacles"
    assert recorded_env("models/dr-full-v2").randomize == "mine" and recorded_env("models/dr-full-v2").randomize_vehicle
    assert recorded_env(tmp_path) is None
    assert legacy_env("complex") == EnvConfig(layout="complex")


def test_the_sitls_take_the_learners_env_flags():
    """deploy.sitl and deploy.mine_json parse the env with the learner's shared flags
    (add_env_arguments), so every env the learner trains in can be flown."""
    from deploy import mine_json, sitl
    from minesar.sim.env_config import add_env_arguments, env_from_arguments
    import argparse
    ap = argparse.ArgumentParser()
    add_env_arguments(ap)
    assert env_from_arguments(ap.parse_args([])) == EnvConfig().validate()
    got = env_from_arguments(ap.parse_args(["--layout", "complex", "--randomize-obstacles", "--randomize-vehicle"]))
    assert got == EnvConfig(layout="complex", randomize="obstacles", randomize_vehicle=True)
    base = EnvConfig(randomize="mine", ranges={"pillars": [3, 8]}).validate()
    assert env_from_arguments(ap.parse_args(["--randomize-layout"]), base).ranges == {}
    assert env_from_arguments(ap.parse_args(["--no-randomize"]), base).randomize == "none"
    with pytest.raises(EnvConfigError, match="env.layout"):
        env_from_arguments(ap.parse_args(["--layout", "no-such-layout"]))
    import contextlib
    import io
    learner_help = build_parser().format_help()
    for mod in (sitl, mine_json):
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
            mod.main(["--help"])
        for flag in ("--layout", "--randomize-obstacles", "--randomize-layout", "--randomize-mine", "--no-randomize",
                     "--randomize-vehicle"):
            assert flag in out.getvalue() and flag in learner_help, (mod.__name__, flag)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert sitl.main(["--layout", "no-such-layout"]) == 2
    assert "env.layout" in err.getvalue()
