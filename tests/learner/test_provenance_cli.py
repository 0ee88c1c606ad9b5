"""Provenance (config.yaml and the first metrics line say how a run was trained) and the
training flags behind the published runs: --no-curiosity, --stage1-only,
--randomize-layout, --max-minutes."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

from learner.config import load_config

ROOT = Path(__file__).resolve().parents[2]
TINY = """
max_steps: 100000000
checkpoint_every: 1000
agents:
  uav: {buffer_size: 256, batch_size: 128, num_epoch: 1, time_horizon: 32, hidden_units: 16}
  ugv: {buffer_size: 256, batch_size: 128, num_epoch: 1, time_horizon: 32, hidden_units: 16}
stage: {window: 256, threshold: -1.0e9, count: 1}
"""
MAX_MINUTES = 0.2  # a few hundred tiny updates; only --max-minutes ends the run


def test_flags_are_applied_and_recorded(tmp_path):
    """One short local run with every flag; the stage-1 threshold promotes at once, so only
    --stage1-only keeps it in stage 1, and only --max-minutes stops it (max_steps is 1e8)."""
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    runs = tmp_path / "runs"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "learner", "--local", "--envs", "2", "--workers", "1", "--quiet",
                        "--no-tensorboard", "--config", str(cfg), "--runs-dir", str(runs), "--run-id", "flags",
                        "--no-curiosity", "--stage1-only", "--randomize-layout", "--seed", "7",
                        "--max-minutes", str(MAX_MINUTES)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-3000:]
    assert wall < MAX_MINUTES * 60 + 30, f"--max-minutes {MAX_MINUTES} ran {wall:.0f} s"
    run = runs / "flags"
    used = load_config(run / "config.yaml")      # provenance does not stop the file from reloading
    assert used.seed == 7 and not used.stage.promote
    assert not any(c.curiosity_enabled for c in used.agents.values())
    prov = yaml.safe_load((run / "config.yaml").read_text())["provenance"]
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(lines) >= 2, "the run made a few updates before --max-minutes stopped it"
    assert lines[0]["provenance"] == json.loads(json.dumps(prov))
    assert all("provenance" not in x for x in lines[1:])
    assert prov["env"]["randomize_layout"] is True and prov["env"]["layout"] == "original"
    assert prov["env"]["randomization_ranges"]["fork_angle"] == [35.0, 70.0]
    assert prov["stage"]["promote"] is False and prov["curiosity_enabled"] == {"uav": False, "ugv": False}
    assert prov["seed"] == 7 and "--randomize-layout" in prov["argv"]
    for lib in ("minesar", "torch", "pymunk", "zenoh"):
        assert prov["versions"][lib] not in ("", "not installed"), (lib, prov["versions"])
    assert all(x["randomize_layout"] is True for x in lines)
    # the flags acted: no curiosity losses, never promoted (threshold -1e9 would promote at once)
    assert all(x["stage"] == 1 for x in lines) and lines[-1]["stage_counter"] >= 1
    assert all(x["uav/icm_forward_loss"] == 0.0 and x["uav/intrinsic_reward_mean"] == 0.0 for x in lines)
    assert lines[-1]["env_steps"] > 0 and lines[-1]["update"] == len(lines)
