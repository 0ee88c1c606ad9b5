"""Trainer config: paper.yaml is the paper's table; bad input names the dotted key."""
from pathlib import Path

import pytest
import yaml

from learner.config import config_to_dict, default_config, load_config, save_config

PAPER = Path(__file__).resolve().parents[2] / "configs" / "paper.yaml"


def test_paper_yaml_is_the_paper_table():
    cfg = load_config(PAPER)
    uav, ugv = cfg.agents["uav"], cfg.agents["ugv"]
    table = {  # key: (UAV, UGV)
        "learning_rate": (3e-4, 2e-4), "beta": (0.03, 0.03), "epsilon": (0.2, 0.3), "lambd": (0.95, 0.95),
        "learning_rate_schedule": ("linear", "linear"), "extrinsic_gamma": (0.99, 0.99),
        "extrinsic_strength": (1.0, 1.0), "curiosity_gamma": (0.99, 0.99), "curiosity_strength": (0.02, 0.05),
        "curiosity_learning_rate": (3e-4, 3e-4),
    }
    for key, (a, b) in table.items():
        assert (getattr(uav, key), getattr(ugv, key)) == (a, b), key
    assert (cfg.stage.window, cfg.stage.threshold, cfg.stage.count, cfg.stage.single_stage) == (10000, 5000.0, 50, False)
    assert uav.hidden_units == 256 and uav.num_layers == 2 and uav.curiosity_encoding_size == 128
    assert cfg.reward_scale == 0.001
    assert config_to_dict(cfg) == config_to_dict(default_config())


def write(tmp_path, data) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    "data, pattern",
    [
        ({"max_stepz": 5}, r"max_stepz: unknown key"),
        ({"stage": {"windows": 5}}, r"stage\.windows: unknown key"),
        ({"agents": {"uav": {"learnig_rate": 1e-3}}}, r"agents\.uav\.learnig_rate: unknown key, allowed: \[.*'learning_rate'"),
        ({"agents": {"tank": {}}}, r"agents\.tank: unknown agent"),
        ({"agents": {"uav": {"epsilon": 1.5}}}, r"agents\.uav\.epsilon: 1\.5 out of range, allowed: in \(0\.0, 1\.0\)"),
        ({"agents": {"ugv": {"learning_rate": 0}}}, r"agents\.ugv\.learning_rate: 0\.0 out of range, allowed: in \(0\.0, 1\.0\]"),
        ({"agents": {"ugv": {"lambd": -0.1}}}, r"agents\.ugv\.lambd: .* out of range"),
        ({"agents": {"uav": {"learning_rate_schedule": "cosine"}}}, r"learning_rate_schedule: 'cosine' not allowed, allowed: one of \['linear', 'constant'\]"),
        ({"agents": {"uav": {"buffer_size": 2.5}}}, r"agents\.uav\.buffer_size: 2\.5 is not an integer"),
        ({"agents": {"uav": {"num_epoch": True}}}, r"agents\.uav\.num_epoch: True is not an integer"),
        ({"agents": {"uav": {"value_clip": "yes"}}}, r"agents\.uav\.value_clip: 'yes' is not a boolean"),
        ({"agents": {"uav": {"beta": "lots"}}}, r"agents\.uav\.beta: 'lots' is not a number"),
        ({"agents": {"uav": {"batch_size": 8192, "buffer_size": 4096}}}, r"agents\.uav\.batch_size: 8192 .* <= buffer_size \(4096\)"),
        ({"reward_scale": 0.0}, r"reward_scale: 0\.0 out of range"),
        ({"agents": {"uav": {"curiosity_inputs": "sensors"}}},
         r"agents\.uav\.curiosity_inputs: 'sensors' not allowed, allowed: one of \['observation', 'without_prev_action'\]"),
        ({"agents": {"uav": {"curiosity_schedule": "cosine"}}}, r"agents\.uav\.curiosity_schedule: 'cosine' not allowed"),
        ({"stage": {"count": 0}}, r"stage\.count: 0 out of range, allowed: in \[1, inf\]"),
        ({"stage": 3}, r"stage: expected a mapping"),
        ({"agents": {"uav": {"max_grad_norm": float("nan")}}}, r"max_grad_norm: nan is not a number"),
    ],
)
def test_bad_config_names_the_key(tmp_path, data, pattern):
    with pytest.raises(ValueError, match=pattern) as err:
        load_config(write(tmp_path, data))
    assert "c.yaml" in str(err.value)


def test_partial_config_takes_defaults_and_accepts_e_notation(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("agents:\n  uav:\n    learning_rate: 1e-3\nmax_steps: 2.0e+6\n")  # PyYAML reads 1e-3 as a str
    cfg = load_config(p)
    assert cfg.agents["uav"].learning_rate == 1e-3 and cfg.max_steps == 2_000_000
    assert cfg.agents["ugv"].learning_rate == 2e-4 and cfg.agents["uav"].epsilon == 0.2


def test_round_trip_and_missing_file(tmp_path):
    cfg = load_config(PAPER)
    cfg.agents["ugv"].curiosity_enabled = False
    again = load_config(save_config(cfg, tmp_path / "out.yaml"))
    assert config_to_dict(again) == config_to_dict(cfg)
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        load_config(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="top level must be a mapping"):
        load_config(tmp_path / "bad.yaml")
