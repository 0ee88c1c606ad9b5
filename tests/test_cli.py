"""The command lines: --help texts, and bad input refused with exit code 2 before any work starts."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------ --help
@pytest.mark.parametrize("module, flags", [
    ("learner", ["--local", "--envs", "--config", "--layout", "--run-id", "--max-steps", "--resume"]),
    ("minesar.eval", ["--checkpoint", "--episodes", "--workers", "--json"]),
    ("minesar.render", ["--layout", "--out"]),
])
def test_help(module, flags):
    r = run("-m", module, "--help")
    assert r.returncode == 0, r.stderr
    assert "usage:" in r.stdout.lower()
    assert f"python -m {module}" in r.stdout
    for flag in flags:
        assert flag in r.stdout, f"{module} --help does not mention {flag}"


# ------------------------------------------------------------------ learner: bad config / layout
BAD_CONFIGS = [
    # (yaml text, the dotted key the error must name)
    ("agents:\n  uav:\n    bogus_key: 1\n", "agents.uav.bogus_key"),
    ("agents:\n  ugv:\n    epsilon: 1.5\n", "agents.ugv.epsilon"),
    ("agents:\n  uav:\n    buffer_size: 0\n", "agents.uav.buffer_size"),
    ("stage:\n  window: -3\n", "stage.window"),
    ("reward_scale: 0\n", "reward_scale"),
    ("not_a_key: 3\n", "not_a_key"),
    ("agents:\n  uav:\n    learning_rate: fast\n", "agents.uav.learning_rate"),
]


def _learner_local(tmp_path: Path, *extra: str) -> tuple[subprocess.CompletedProcess, float, Path]:
    runs = tmp_path / "runs"
    t = time.monotonic()
    r = run("-m", "learner", "--local", "--envs", "2", "--workers", "1", "--max-steps", "1000", "--quiet",
            "--runs-dir", str(runs), "--run-id", "cli", *extra, timeout=60)
    return r, time.monotonic() - t, runs / "cli"


@pytest.mark.parametrize("text, key", BAD_CONFIGS, ids=[k for _, k in BAD_CONFIGS])
def test_learner_bad_config_exits_2_before_workers(tmp_path, text, key):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    r, dt, run_dir = _learner_local(tmp_path, "--config", str(bad))
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert key in r.stderr, r.stderr
    assert "error" in r.stderr.lower()
    assert "Traceback" not in r.stderr
    assert dt < 20, f"took {dt:.1f} s: work started before the config was checked?"
    # refused before LearnerCore/LocalTrainer ran: no run folder, no checkpoints
    assert not run_dir.exists(), sorted(p.name for p in run_dir.rglob("*"))
    assert not list(tmp_path.rglob("*.pt"))


def test_learner_missing_config_exits_2(tmp_path):
    r, dt, run_dir = _learner_local(tmp_path, "--config", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2, r.stderr
    assert "nope.yaml" in r.stderr and "Traceback" not in r.stderr
    assert not run_dir.exists()


def test_learner_bad_layout_exits_2(tmp_path):
    r, dt, run_dir = _learner_local(tmp_path, "--layout", "no_such_layout_xyz")
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "no_such_layout_xyz" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert dt < 20
    assert not run_dir.exists()


# ------------------------------------------------------------------ eval
def test_eval_missing_checkpoint_exits_2():
    r = run("-m", "minesar.eval", "--checkpoint", "/nonexistent", "--episodes", "1", "--workers", "1", timeout=30)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "/nonexistent" in r.stderr and "not found" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_eval_needs_checkpoint():
    r = run("-m", "minesar.eval", timeout=30)
    assert r.returncode == 2
    assert "--checkpoint" in r.stderr


# ------------------------------------------------------------------ render
def test_render_writes_png(tmp_path):
    out = tmp_path / "layout.png"
    r = run("-m", "minesar.render", "--layout", "complex", "--out", str(out), timeout=60)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.stat().st_size > 1000
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert str(out) in r.stdout


def test_render_bad_layout_exits_2(tmp_path):
    out = tmp_path / "x.png"
    r = run("-m", "minesar.render", "--layout", "no_such_layout_xyz", "--out", str(out), timeout=30)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "no_such_layout_xyz" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()
