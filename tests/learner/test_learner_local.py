"""The in-process driver end to end: a few updates, metrics, checkpoints, resume, evaluation."""
import dataclasses
import json

import pytest
import torch

from learner.config import default_config
from learner.core import LearnerCore
from learner.local import LocalTrainer
from minesar.eval import evaluate, load_agents

torch.set_num_threads(1)


def small_config(**kw):
    cfg = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=512, batch_size=256, num_epoch=1, time_horizon=32,
                                     hidden_units=32) for a, c in cfg.agents.items()}
    return dataclasses.replace(cfg, agents=agents, checkpoint_every=2, **kw)


@pytest.mark.timeout(180)
def test_local_run_writes_metrics_checkpoints_and_resumes(tmp_path):
    cfg = small_config(max_steps=1536)
    run = tmp_path / "r1"
    t = LocalTrainer(cfg, str(run), num_envs=4, workers=2, quiet=True)
    t.run(max_wall_s=120)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(lines) >= 3
    for key in ("env_steps", "wall_s", "stage", "stage_counter", "uav/mean_return", "uav/arrival_rate",
                "uav/episodes", "uav/intrinsic_reward_mean", "uav/policy_loss", "uav/value_loss",
                "uav/icm_forward_loss", "uav/entropy", "samples_per_s", "policy_lag_max"):
        assert key in lines[-1], key
    assert [m["version"] for m in lines] == list(range(1, len(lines) + 1))
    assert (run / "config.yaml").is_file() and (run / "checkpoints" / "latest.pt").is_file()
    assert (run / "policies" / "uav.pt").is_file()
    steps_before = lines[-1]["env_steps"]
    # a second start without --resume refuses to overwrite the run
    with pytest.raises(FileExistsError):
        LearnerCore(cfg, run)
    # resume continues the counters
    cfg2 = dataclasses.replace(cfg, max_steps=steps_before + 1024)
    t2 = LocalTrainer(cfg2, str(run), num_envs=4, workers=2, resume=True, quiet=True)
    assert t2.core.env_steps >= steps_before and t2.core.version == len(lines)
    t2.run(max_wall_s=120)
    lines2 = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines2[-1]["env_steps"] > steps_before and lines2[-1]["version"] > lines[-1]["version"]
    # evaluation reads the checkpoint without any learner code
    pols, stage = load_agents(run)
    assert set(pols) == {"uav", "ugv"} and stage == 1
    res = evaluate(run / "checkpoints" / "latest.pt", "original", episodes=4, workers=1, seed=0)
    # stage 1: success is the UAV's arrival, over 4 episodes
    assert res["episodes"] == 4 and res["stage"] == 1 and res["success_rate"] == res["uav_arrival_rate"]
    assert res["success_rate"] * 4 == round(res["success_rate"] * 4)
    assert res["ci95"][0] <= res["success_rate"] <= res["ci95"][1]


def test_stage_switch_reaches_workers(tmp_path):
    """With a trivial threshold the controller promotes at once; the workers follow into stage 2."""
    cfg = small_config(max_steps=4096)
    cfg = dataclasses.replace(cfg, stage=dataclasses.replace(cfg.stage, window=256, threshold=-1e9, count=1))
    run = tmp_path / "r2"
    t = LocalTrainer(cfg, str(run), num_envs=4, workers=1, quiet=True)
    t.run(max_wall_s=120)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines[0]["stage"] == 2 or lines[1]["stage"] == 2
    assert any(m.get("ugv/policy_loss") is not None for m in lines), "the UGV trains in stage 2"
    assert any(m["ugv/episodes"] > 0 for m in lines)


def test_wilson_interval():
    from minesar.eval import wilson_interval
    lo, hi = wilson_interval(891, 1000)
    assert 0.870 < lo < 0.872 and 0.908 < hi < 0.910
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_sigint_writes_a_final_checkpoint_and_resume_continues(tmp_path):
    """Ctrl-C on `python -m learner --local`: clean exit, checkpoint on disk, --resume picks it up."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from learner.checkpoint import load_checkpoint

    root = Path(__file__).resolve().parents[2]
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("agents:\n  uav: {buffer_size: 256, batch_size: 128, num_epoch: 1, time_horizon: 32, hidden_units: 32}\n"
                   "  ugv: {buffer_size: 256, batch_size: 128, num_epoch: 1, time_horizon: 32, hidden_units: 32}\n")
    args = [sys.executable, "-m", "learner", "--local", "--envs", "2", "--workers", "1", "--config", str(cfg),
            "--run-id", "sig", "--runs-dir", str(tmp_path / "runs"), "--quiet"]
    metrics = tmp_path / "runs" / "sig" / "metrics.jsonl"
    p = subprocess.Popen(args, cwd=root)
    t = time.monotonic()
    while time.monotonic() - t < 90 and (not metrics.exists() or len(metrics.read_text().splitlines()) < 2):
        time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    assert p.wait(timeout=60) == 0
    ck = load_checkpoint(tmp_path / "runs" / "sig" / "checkpoints" / "latest.pt")
    done = ck["counters"]["env_steps"]
    n_lines = len(metrics.read_text().splitlines())
    assert done >= 512 and ck["counters"]["updates"] == n_lines
    # resume and run a little further
    p = subprocess.Popen(args + ["--resume", "--max-steps", str(done + 512)], cwd=root)
    assert p.wait(timeout=120) == 0
    lines = [json.loads(x) for x in metrics.read_text().splitlines()]
    assert len(lines) > n_lines and lines[n_lines]["version"] == n_lines + 1 and lines[-1]["env_steps"] > done
    # The step budget is counted in collected steps; the last update may lie up to one buffer before it,
    # so the budget is checked on the final checkpoint, not on the last metrics line.
    ck = load_checkpoint(tmp_path / "runs" / "sig" / "checkpoints" / "latest.pt")
    assert ck["counters"]["env_steps"] >= done + 512 and ck["counters"]["updates"] == len(lines)
