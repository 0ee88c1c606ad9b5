"""The recipe sweep's summaries and tables come from the runs' own rows and JSONs."""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from experiments import recipe_seeds, recipe_table
from experiments.recipe_plan import VARIANTS, apply_overrides, by_name


def rows():
    return [
        {"env_steps": 4096, "wall_s": 2.0, "stage": 1},
        {"env_steps": 900_000, "wall_s": 300.0, "stage": 2},
        {"env_steps": 1_000_000, "wall_s": 340.0, "stage": 2, "eval/success_rate": 0.62, "eval/env_steps": 950_000,
         "eval/wall_s": 320.0, "eval/version": 230, "eval/uav_arrival_rate": 0.9},
        {"env_steps": 1_200_000, "wall_s": 420.0, "stage": 2, "eval/success_rate": 0.97, "eval/env_steps": 1_150_000,
         "eval/wall_s": 400.0, "eval/version": 280, "eval/uav_arrival_rate": 1.0, "eval/policies": "runs/x/evals/v000280"},
        {"env_steps": 3_000_000, "wall_s": 1100.0, "stage": 2, "eval/success_rate": 0.99, "eval/env_steps": 2_950_000,
         "eval/wall_s": 1080.0, "eval/version": 700, "eval/uav_arrival_rate": 1.0},
    ]


def test_the_run_summary_finds_promotion_and_the_first_good_evaluation():
    s = recipe_seeds.summarize_run(rows())
    assert s["stage2_at_env_steps"] == 900_000
    assert s["first_good_eval"]["env_steps"] == 1_150_000 and s["first_good_eval"]["wall_s"] == 400.0
    assert [e["success_rate"] for e in s["evals"]] == [0.62, 0.97, 0.99] and s["env_steps"] == 3_000_000
    never = recipe_seeds.summarize_run([r for r in rows() if r.get("eval/success_rate", 0) < 0.9])
    assert never["first_good_eval"] is None


def test_overrides_set_dotted_keys_without_touching_the_recipe():
    base = {"stage": {"count": 20, "window": 10000}, "env": {"randomize": "obstacles", "ranges": {"pillars": [3, 8]}}}
    out = apply_overrides(base, by_name("paper-gate").overrides)
    assert out["stage"] == {"count": 50, "window": 10000} and base["stage"]["count"] == 20
    assert apply_overrides(base, by_name("wide-ranges").overrides)["env"]["ranges"]["pillars"] == [3, 8]
    assert len(by_name("recipe").seeds) == 10 and len(by_name("recipe-no-icm").seeds) >= 3
    assert all(len(v.seeds) >= 5 for v in VARIANTS if v.name != "recipe" and not v.name.endswith("no-icm"))


def result(seed, original, complex_, good_wall=400.0, load=1.5, variant="recipe"):
    s = recipe_seeds.summarize_run(rows())
    s["first_good_eval"]["wall_s"] = good_wall
    return {"variant": variant, "label": by_name(variant).label, "seed": seed, **s,
            "final": {"original": {"success_rate": original},
                      "complex": {"success_rate": complex_, "uav_arrival_rate": complex_}},
            "machine": {"load_median": load, "cores": 2}}


def test_tables_count_seeds_that_meet_both_goals_and_keep_loaded_runs_out_of_the_time_median(tmp_path):
    for r in (result(0, 1.0, 0.9, 300.0), result(1, 0.99, 0.80, 500.0), result(2, 0.96, 0.86, 9999.0, load=4.0)):
        (tmp_path / f"recipe-s{r['seed']}.json").write_text(json.dumps(r))
    got = recipe_table.load(tmp_path)
    s = recipe_table.variant_summary(got, "recipe")
    assert s["solved"] == 2 and s["n"] == 3            # seed 1 misses complex's 85 %
    assert s["median_min_to_95"] == 400.0 / 60          # (300 + 500) / 2 s: the loaded run is left out
    text = recipe_table.render(got)
    assert "| 1 | 1.15 M | 8.3 min | 0.90 M | 3.00 M | 99.0% | 80.0% | no |" in text
    assert "(loaded)" in text and "| PPO2-ICM, MineSAR recipe | 3 | 2 of 3 |" in text
    shared = result(3, 1.0, 0.9, 60.0)
    shared["machine"]["shared"] = True   # a low load average, but other work beside it
    (tmp_path / "recipe-s3.json").write_text(json.dumps(shared))
    assert recipe_table.variant_summary(recipe_table.load(tmp_path), "recipe")["median_min_to_95"] == 400.0 / 60


def test_the_models_table_names_the_ranges_a_run_set():
    from experiments.ship_model import randomization_short
    assert randomization_short({"ranges": {"rocks": [4, 8]}}).endswith("redrawn; rocks 4-8)")
    assert randomization_short({"randomize_vehicle": True}).endswith("redrawn; vehicle randomised)")
    assert randomization_short({"ranges": {"rocks": [4, 8], "victim_distance_jitter": 5.5}}).endswith(
        "redrawn; rocks 4-8, victim distance ±5.5 m)")


def test_a_run_ships_as_a_model_folder_that_eval_and_the_models_table_take(tmp_path):
    import shutil

    from experiments import models_table, ship_model
    from minesar.eval import load_agents
    root = Path(__file__).resolve().parents[2]
    runs, models = tmp_path / "runs", tmp_path / "models"
    pol = runs / "recipe-s0" / "policies"
    pol.mkdir(parents=True)
    for a in ("uav", "ugv"):
        shutil.copy2(root / "models" / "mine-v1" / f"{a}.pt", pol / f"{a}.pt")
    shutil.copy2(root / "models" / "mine-v1" / "config.yaml", runs / "recipe-s0" / "config.yaml")
    for lay, rate in (("original", 0.99), ("complex", 0.9)):
        (runs / f"recipe-s0.eval_{lay}.json").write_text(json.dumps(
            {"episodes": 1000, "seed": 0, "success_rate": rate, "ci95": [rate - 0.01, rate + 0.005],
             "uav_arrival_rate": 1.0, "collision_rate": 0.0, "timeout_rate": 0.0, "mean_episode_s": 11.0}))
    r = {**result(0, 0.99, 0.9), "run_id": "recipe-s0", "config": {"env": {"layout": "original", "randomize": "obstacles"}},
         "commands": {"train": "bash scripts/launch_local.sh --seed 0", "eval": []}}
    res = tmp_path / "recipe-s0.json"
    res.write_text(json.dumps(r))
    out = ship_model.ship(res, "recipe-s0", runs, models)
    pols, stage = load_agents(out)
    assert set(pols) == {"uav", "ugv"} and stage >= 1
    m = json.loads((out / "model.json").read_text())
    assert m["eval"]["complex"]["success_rate"] == 0.9 and m["run_id"] == "recipe-s0"
    assert "| `recipe-s0` |" in models_table.table(tmp_path)
    assert m["randomization_short"] == "the MineSAR recipe (obstacles, victim distance and start poses redrawn)"
    with pytest.raises(FileExistsError):
        ship_model.ship(res, "recipe-s0", runs, models)


def test_a_model_names_the_recipe_it_trained_on():
    """The models table must not call a third-recipe run "the MineSAR recipe": the words follow the
    variant's baselines to the recipe it changed, not its name."""
    from experiments import ship_model
    from experiments.recipe_plan import THIRD_RECIPE, recipe_of
    assert recipe_of("recipe") == recipe_of("live-icm") == recipe_of("recipe-no-icm") == "the MineSAR recipe"
    assert recipe_of("third-recipe") == recipe_of("vehicle-dr") == recipe_of("frame-offset-icm") == "the third MineSAR recipe"
    assert recipe_of("start-yaw") == "the third MineSAR recipe"   # over protocol-rocks, over the third recipe
    # every variant whose overrides take the mirror back ran on the third recipe, save the mirror's own ablation
    no_mirror = [v.name for v in VARIANTS if v.overrides.get("agents.uav.mirror_symmetric") is False]
    assert all(recipe_of(n) == "the third MineSAR recipe" for n in no_mirror if n != "live-icm")
    # recipe.yaml sets every one of THIRD_RECIPE's keys, each to another value than the third recipe's
    recipe = recipe_seeds.variant_config(by_name("recipe"), 3_000_000)

    def at(cfg, dotted):
        for part in dotted.split("."):
            cfg = cfg[part]
        return cfg
    assert all(at(recipe, k) != v for k, v in THIRD_RECIPE.items())
    words = ship_model.randomization_short({"ranges": {"rocks": [4, 8]}}, recipe_of("vehicle-dr"))
    assert words.startswith("the third MineSAR recipe (") and "rocks 4-8" in words


def test_ablation_table_compares_a_variant_with_its_baseline_on_the_same_seeds(tmp_path):
    # live-icm (the recipe without the mirror) is measured against the recipe; yaw-rocks ran over the
    # third recipe, start-yaw over the second (protocol-rocks)
    runs = [result(0, 1.0, 0.9), result(1, 1.0, 0.5), result(2, 1.0, 0.95),
            result(0, 1.0, 0.6, variant="third-recipe"), result(0, 1.0, 0.99, variant="yaw-rocks"),
            result(0, 1.0, 0.5, variant="live-icm"), result(1, 1.0, 0.99, variant="live-icm"),
            result(0, 1.0, 0.4, variant="protocol-rocks"), result(0, 1.0, 0.99, variant="start-yaw")]
    for r in runs:
        (tmp_path / f"{r['variant']}-s{r['seed']}.json").write_text(json.dumps(r))
    got = recipe_table.load(tmp_path)
    # seeds 0 and 1; the recipe's seed 2 is not counted
    assert recipe_table.baseline_on_same_seeds(got, "live-icm") == "1 of 2 (recipe; complex mean 70.0%)"
    assert recipe_table.baseline_on_same_seeds(got, "start-yaw") == "0 of 1 (protocol-rocks; complex mean 40.0%)"
    assert recipe_table.baseline_on_same_seeds(got, "yaw-rocks") == "0 of 1 (third-recipe; complex mean 60.0%)"
    assert recipe_table.baseline_on_same_seeds(got, "paper-gate") == "—"
    row = next(line for line in recipe_table.render(got).splitlines() if line.startswith(f"| {by_name('live-icm').label} |"))
    assert row.startswith(f"| {by_name('live-icm').label} | 2 | 1 of 2 | 1 of 2 (recipe; complex mean 70.0%) |")


def test_every_variants_baseline_is_in_the_plan_and_a_result_of_an_unknown_variant_is_refused(tmp_path):
    names = {v.name for v in VARIANTS}
    assert all(v.baseline in names and v.baseline != v.name for v in VARIANTS if v.name != "recipe")
    (tmp_path / "gone-s0.json").write_text(json.dumps(result(0, 1.0, 0.9) | {"variant": "gone"}))
    with pytest.raises(ValueError, match="gone"):
        recipe_table.render(recipe_table.load(tmp_path))


def test_a_candidate_stops_once_the_goal_on_enough_seeds_is_out_of_reach(tmp_path, capsys):
    # deep-victim's plan is 10 seeds, the recipe's misses first; 9 of 10 must meet the goal
    order = list(by_name("deep-victim").seeds)
    for seed, complex_ in zip(order[:3], (0.99, 0.5, 0.9)):        # one miss: 9 of 10 still possible
        (tmp_path / f"deep-victim-s{seed}.json").write_text(json.dumps(result(seed, 1.0, complex_, variant="deep-victim")))
    assert recipe_seeds.out_of_reach("deep-victim", order, 9, tmp_path) is None
    assert recipe_seeds.main(["--variant", "deep-victim", "--goal-seeds", "9", "--out", str(tmp_path), "--dry-run"]) == 0
    planned = capsys.readouterr().out
    assert planned.count("[dry-run] bash") == 7 and "stopping" not in planned    # the seven not yet run
    (tmp_path / f"deep-victim-s{order[3]}.json").write_text(json.dumps(result(order[3], 1.0, 0.6, variant="deep-victim")))
    why = recipe_seeds.out_of_reach("deep-victim", order, 9, tmp_path)
    assert why and f"seeds {min(order[1], order[3])}, {max(order[1], order[3])}" in why
    assert recipe_seeds.main(["--variant", "deep-victim", "--goal-seeds", "9", "--out", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "stopping deep-victim: 2 of its 10 seeds missed the goal" in out and "[dry-run] bash" not in out
    assert recipe_seeds.main(["--variant", "deep-victim", "--goal-seeds", "0", "--out", str(tmp_path)]) == 2


def test_misses_are_counted_by_their_first_shortfall(tmp_path):
    never = result(3, 0.475, 0.475) | {"stage2_at_env_steps": None}
    uav_short, ugv_short = result(1, 1.0, 0.5), result(4, 1.0, 0.6)
    uav_short["final"]["complex"]["uav_arrival_rate"] = 0.52   # flies into the wrong branch
    ugv_short["final"]["complex"]["uav_arrival_rate"] = 1.0    # arrives; the UGV hits a pillar
    runs = [result(0, 1.0, 0.9), uav_short, result(2, 0.9, 0.2), never, ugv_short,
            result(0, 1.0, 0.3, variant="paper-gate") | {"stage2_at_env_steps": None}]
    assert [recipe_table.miss_kind(r) for r in runs] == [
        "goal met", "complex: the UAV short", "original below goal", "never promoted", "complex: the UGV short",
        "never promoted"]
    text = recipe_table.miss_table(runs)
    assert "| PPO2-ICM, MineSAR recipe | 5 | 1 | 1 | 1 | 1 | 1 |" in text
    assert f"| {by_name('paper-gate').label} | 1 | 0 | 1 | 0 | 0 | 0 |" in text
    assert text.splitlines()[-1] == "| **every run** | 6 | 1 | 2 | 1 | 1 | 1 |"
    no_arrival = result(5, 1.0, 0.5)
    del no_arrival["final"]["complex"]["uav_arrival_rate"]
    with pytest.raises(ValueError, match="uav_arrival_rate"):
        recipe_table.miss_kind(no_arrival)   # a complex miss without the UAV's figure cannot be split


def test_every_variants_config_is_one_the_learner_accepts(tmp_path):
    """A variant whose overrides the learner refuses would fail only when its turn comes in a
    sweep of hours: each is loaded here as recipe_seeds writes it."""
    import yaml

    from experiments.recipe_seeds import RECIPE
    from learner.config import load_config
    for v in VARIANTS:
        path = tmp_path / f"{v.name}.yaml"
        path.write_text(yaml.safe_dump(apply_overrides(yaml.safe_load(RECIPE.read_text()), v.overrides)))
        cfg = load_config(path)
        assert cfg.env.layout == "original", v.name      # every variant trains on original only
    assert load_config(tmp_path / "history-deep.yaml").env.obs_dims()["uav"] == 4 * 34


def test_the_load_of_a_resumed_run_covers_every_session_it_trained_in(tmp_path):
    """A resumed run's first good evaluation may have come in an earlier session: the load that
    judges its timing is every session's, read back from the run's folder, not only the last one's."""
    log = tmp_path / "run" / "load.txt"
    log.parent.mkdir()
    log.write_text("1 9.50\n2 9.50\n3 9.5")          # an earlier, loaded session (its last line cut short)
    with recipe_seeds.LoadSampler(log, every_s=0.02) as s:
        while len(s.samples) < 3:
            time.sleep(0.01)
    summary = s.summary()
    assert summary["load_samples"] == 3 + len(s.samples)   # the cut line did not swallow this session's first
    assert summary["load_max"] >= 9.5
    assert recipe_seeds.LoadSampler(None).summary()["load_samples"] == 1   # nothing sampled: the load now


def test_every_committed_result_is_what_its_variant_trains_today(tmp_path):
    """A variant's overrides are over recipe.yaml as it is now: when the recipe changes, every variant
    that ran on the old one must be rewritten to say the same config again, or its committed results
    stop being reproducible by ``recipe_seeds --variant V``. Compared as the learner reads them (a key
    left at its default equals the default written out)."""
    import dataclasses

    import yaml

    from learner.config import load_config

    def resolved(path):   # a range left at the generator's default equals that default written out
        cfg = load_config(path)
        return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, ranges=cfg.env.effective_ranges()))
    results = sorted(recipe_seeds.OUT.glob("*.json"))
    assert len(results) >= 10
    for path in results:
        r = json.loads(path.read_text())
        ran, now = tmp_path / "ran.yaml", tmp_path / "now.yaml"
        ran.write_text(yaml.safe_dump(r["config"]))
        now.write_text(yaml.safe_dump(recipe_seeds.variant_config(by_name(r["variant"]), r["config"].get(
            "stop_at_steps", r["config"]["max_steps"]))))
        assert resolved(ran) == resolved(now), path.name
