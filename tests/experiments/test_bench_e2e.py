"""experiments.bench_e2e's --set: the keys it sets are the only difference between its two arms."""
import pytest
import yaml

from experiments.bench_e2e import parse_sets
from experiments.recipe_plan import apply_overrides
from learner.config import config_from_dict


def test_set_values_are_yaml_and_a_malformed_one_is_refused():
    assert parse_sets(["env.uav_history_steps=[0, 10, 20, 40]", "stage.count=5"]) == {
        "env.uav_history_steps": [0, 10, 20, 40], "stage.count": 5}
    for bad in ("env.uav_history_steps", "=3"):
        with pytest.raises(SystemExit, match="want KEY=VALUE"):
            parse_sets([bad])


def test_the_changed_arm_is_the_config_with_those_keys_and_nothing_else():
    from pathlib import Path
    recipe = yaml.safe_load((Path(__file__).resolve().parents[2] / "learner" / "configs" / "recipe.yaml").read_text())
    changed = apply_overrides(recipe, parse_sets(["env.uav_history_steps=[0, 10]"]))
    a, b = config_from_dict(recipe), config_from_dict(changed)
    assert b.env.obs_dims()["uav"] == 2 * a.env.obs_dims()["uav"]
    assert b.env.ranges == a.env.ranges and b.stage == a.stage and b.agents == a.agents
