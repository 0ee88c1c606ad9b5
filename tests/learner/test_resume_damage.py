"""Resume that survives damage, and samples buffered at a checkpoint are not lost."""
from __future__ import annotations

import dataclasses
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learner.config import default_config, save_config
from learner.core import LearnerCore
from minesar.nn.policy import Policy
from minesar.segment import EpisodeStat, Segment
from minesar.sim.spec import OBS_DIM

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]


def tiny(**kw):
    base = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=128, batch_size=64, num_epoch=1, hidden_units=16)
              for a, c in base.agents.items()}
    return dataclasses.replace(base, agents=agents, checkpoint_every=2, keep_checkpoints=5, **kw)


def feed(core: LearnerCore, n: int, t: int = 64, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    pol = Policy.from_state(core.trainers["uav"].policy_state(core.stage))
    for _ in range(n):
        obs = rng.normal(size=(t, OBS_DIM["uav"])).astype(np.float32)
        a, logp = pol.act_with_logp(obs)
        seg = Segment("uav", obs, a, logp, rng.normal(size=t).astype(np.float32), np.zeros(t, bool),
                      np.zeros(t, bool), rng.normal(size=obs.shape).astype(np.float32),
                      policy_version=core.version, stage=core.stage)
        core.add_episodes([EpisodeStat("uav", 10.0, t, False, False, True, False)])
        core.add_segment(seg)
        if core.ready():
            core.update()


def trained_run(tmp_path, updates: int = 4) -> Path:
    run = tmp_path / "run"
    core = LearnerCore(tiny(), run, tensorboard=False)
    feed(core, 2 * updates)                 # 128-sample buffers, 64-step segments: 2 segments an update
    assert core.counters["updates"] == updates
    return run


def test_truncated_latest_falls_back_to_newest_numbered_with_a_warning(tmp_path, caplog):
    run = trained_run(tmp_path, updates=4)
    ck = run / "checkpoints"
    assert sorted(p.name for p in ck.glob("ckpt-*.pt")) == ["ckpt-00000002.pt", "ckpt-00000004.pt"]
    (ck / "ckpt-00000004.pt").write_bytes(b"\x00corrupt")          # the newest numbered is damaged too
    data = (ck / "latest.pt").read_bytes()
    (ck / "latest.pt").write_bytes(data[: len(data) // 3])           # truncated
    with caplog.at_level(logging.WARNING, "minesar.learner"):
        core = LearnerCore(tiny(), run, resume=True, tensorboard=False)
    assert core.counters["updates"] == 2 and core.env_steps == 256
    text = caplog.text
    assert "latest.pt unreadable" in text and "ckpt-00000004.pt" in text and "ckpt-00000002.pt" in text
    assert "env steps lost: 256 (the last metrics line had 512)" in text
    feed(core, 2, seed=5)
    line = [x for x in (run / "metrics.jsonl").read_text().splitlines()][-1]
    assert '"resumed_from": "ckpt-00000002.pt"' in line and "env steps lost: 256" in line


def test_no_readable_checkpoint_is_one_line_error(tmp_path):
    run = trained_run(tmp_path, updates=2)
    for p in (run / "checkpoints").glob("*.pt"):
        p.write_bytes(p.read_bytes()[:100])
    with pytest.raises(ValueError) as ei:
        LearnerCore(tiny(), run, resume=True, tensorboard=False)
    msg = str(ei.value)
    assert "\n" not in msg and "no readable checkpoint" in msg and "latest.pt" in msg and "ckpt-00000002.pt" in msg
    # the CLI says it in one line and exits 2
    save_config(tiny(), run / "config.yaml")
    out = subprocess.run([sys.executable, "-m", "learner", "--config", str(run / "config.yaml"), "--run-id", "run",
                          "--runs-dir", str(tmp_path), "--resume", "--quiet", "--no-tensorboard"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr[-2000:]
    err = [x for x in out.stderr.splitlines() if x.startswith("error:")]
    assert len(err) == 1 and "no readable checkpoint" in err[0] and "Traceback" not in out.stderr


def test_buffered_samples_are_saved_with_the_checkpoint(tmp_path):
    run = tmp_path / "run"
    core = LearnerCore(tiny(), run, tensorboard=False)
    feed(core, 3)                                   # one update (128) + 64 samples buffered
    assert core.counters["updates"] == 1 and core.buffered["uav"] == 64 and core.env_steps == 192
    window_steps = core.stage_ctl.state_dict()["window_steps"]
    buffered = [s.obs.copy() for s in core.buffers["uav"]]
    core.save_checkpoint()                          # the final checkpoint at shutdown
    again = LearnerCore(tiny(), run, resume=True, tensorboard=False)
    assert again.env_steps == 192 and again.buffered["uav"] == 64
    assert np.array_equal(again.buffers["uav"][0].obs, buffered[0])
    assert again.stage_ctl.state_dict()["window_steps"] == window_steps
    feed(again, 1, seed=9)                          # 64 more complete the buffer: an update of 128
    assert again.counters["updates"] == 2 and again.buffered["uav"] == 0


def test_resume_refuses_a_changed_curiosity_setting(tmp_path):
    run = trained_run(tmp_path, updates=2)
    cfg = tiny()
    cfg = dataclasses.replace(cfg, agents={a: dataclasses.replace(c, curiosity_enabled=False)
                                           for a, c in cfg.agents.items()})
    with pytest.raises(ValueError, match="curiosity_enabled differs"):
        LearnerCore(cfg, run, resume=True, tensorboard=False)


def _eval(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "minesar.eval", "--episodes", "2", "--workers", "1", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=180)


def test_eval_damaged_files(tmp_path):
    run = trained_run(tmp_path, updates=2)
    (run / "policies" / "uav.pt").write_bytes(b"PK\x03\x04broken")
    out = _eval("--checkpoint", str(run / "policies"))
    err = [x for x in out.stderr.splitlines() if x.strip()]
    assert out.returncode == 2 and len(err) == 1 and err[0].startswith("error:") and "uav.pt" in err[0], out.stderr
    latest = run / "checkpoints" / "latest.pt"
    latest.write_bytes(latest.read_bytes()[:500])
    out = _eval("--checkpoint", str(latest))
    err = [x for x in out.stderr.splitlines() if x.strip()]
    assert out.returncode == 2 and len(err) == 1 and "not a readable checkpoint" in err[0], out.stderr
    # a run folder falls back to the numbered checkpoint beside the damaged latest.pt
    out = _eval("--checkpoint", str(run))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "latest.pt: not a readable checkpoint" in out.stderr and "ckpt-00000002.pt instead" in out.stderr
    assert "2 episodes" in out.stdout
