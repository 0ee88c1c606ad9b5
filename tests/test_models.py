"""The pretrained pairs shipped in models/ still solve the current builtin world.

A change to the world (sensors, dynamics, rewards' episode rules, layouts) that invalidates a
shipped model fails here until the model is retrained and its figures updated."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted(p for p in (ROOT / "models").iterdir() if (p / "model.json").is_file())


def test_models_are_shipped() -> None:
    assert MODELS, "models/ holds no model (model.json + uav.pt + ugv.pt)"


@pytest.mark.parametrize("model", MODELS, ids=lambda p: p.name)
def test_shipped_model_solves_original(model: Path) -> None:
    from minesar.eval import evaluate
    info = json.loads((model / "model.json").read_text())
    assert {"uav.pt", "ugv.pt", "README.md"} <= {p.name for p in model.iterdir()}
    assert sum(p.stat().st_size for p in model.iterdir()) < 2_000_000  # policy files only
    res = evaluate(model, "original", episodes=20, workers=1, seed=1000)
    assert res["stage"] == 2
    assert res["success_rate"] >= 0.8, res
    assert info["eval"]["original"]["success_rate"] >= 0.8


def test_eval_cli_on_a_shipped_model() -> None:
    r = subprocess.run([sys.executable, "-m", "minesar.eval", "--checkpoint", str(MODELS[0].relative_to(ROOT)),
                        "--episodes", "4", "--workers", "1"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "success rate" in r.stdout and "stage 2" in r.stdout


def test_readme_models_table_is_generated() -> None:
    """The README's models table is what experiments.models_table makes of the committed JSON."""
    import experiments.models_table as models_table
    readme = (ROOT / "README.md").read_text()
    block = readme.split(models_table.BEGIN, 1)[1].split(models_table.END, 1)[0]
    assert block.strip() == models_table.table(ROOT).strip()
