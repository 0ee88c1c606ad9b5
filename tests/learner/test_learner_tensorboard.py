"""TensorBoard events mirror metrics.jsonl; --device and --torch-threads for the learner."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.core import LearnerCore, check_device
from learner.tensorboard import TensorBoardLog, available, scalars
from minesar.segment import EpisodeStat, Segment
from minesar.sim.spec import OBS_DIM

torch.set_num_threads(1)


def _small_config():
    cfg = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=128, batch_size=64, num_epoch=1, hidden_units=16)
              for a, c in cfg.agents.items()}
    return dataclasses.replace(cfg, agents=agents)


def _segment(rng: np.random.Generator, t: int = 64) -> Segment:
    obs = rng.normal(size=(t, OBS_DIM["uav"])).astype(np.float32)
    return Segment("uav", obs, rng.uniform(-1, 1, (t, 4)).astype(np.float32), np.zeros(t, np.float32),
                   rng.normal(size=t).astype(np.float32), np.zeros(t, bool), np.zeros(t, bool),
                   np.roll(obs, -1, 0), policy_version=0, stage=1)


def _two_updates(run_dir, **kw) -> LearnerCore:
    core = LearnerCore(_small_config(), run_dir, **kw)
    rng = np.random.default_rng(0)
    for _ in range(2):
        core.add_episodes([EpisodeStat("uav", 12.5, 40, True, False, False, True)])
        while not core.ready():
            core.add_segment(_segment(rng), actor_id="a-0")
        core.update()
    return core


def test_scalars_flatten_nested_and_skip_non_numbers() -> None:
    got = dict(scalars({"a": 1, "b": {"c": 2.5, "d": {"e": True}}, "s": "text", "n": None, "x": float("nan"),
                        "np": np.float32(3.0)}))
    assert got == {"a": 1.0, "b/c": 2.5, "b/d/e": 1.0, "np": 3.0}


@pytest.mark.skipif(not available(), reason="tensorboard not installed (extra 'tensorboard')")
def test_every_metrics_scalar_is_a_tensorboard_scalar(tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    core = _two_updates(tmp_path / "run")
    core.tb.close()
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    acc = EventAccumulator(str(tmp_path / "run"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    want = {t for line in lines for t, _ in scalars(line)}
    assert "uav/policy_loss" in want and "per_actor_samples/a-0" in want
    assert want <= tags
    for i, line in enumerate(lines):
        for tag, value in scalars(line):
            ev = acc.Scalars(tag)[i]
            assert ev.step == line["env_steps"]
            assert ev.value == pytest.approx(value, rel=1e-6, abs=1e-6), tag


def test_no_tensorboard_writes_no_events(tmp_path) -> None:
    core = _two_updates(tmp_path / "run", tensorboard=False)
    assert not core.tb.active
    assert not list((tmp_path / "run").glob("events.out.tfevents.*"))
    assert TensorBoardLog(tmp_path / "x", enabled=False).write({"a": 1.0}, 0) == 0


def test_device_is_checked_and_used(tmp_path) -> None:
    assert check_device("cpu") == torch.device("cpu")
    for bad in ("tpu", "nonsense:x"):
        with pytest.raises(ValueError):
            check_device(bad)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA"):
            LearnerCore(_small_config(), tmp_path / "gpu", device="cuda")
        assert not (tmp_path / "gpu").exists()  # refused before the run folder is made
    core = _two_updates(tmp_path / "run", device="cpu", tensorboard=False)
    assert all(p.device.type == "cpu" for p in core.trainers["uav"].model.parameters())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_updates_run_and_ship_cpu_weights(tmp_path) -> None:
    core = _two_updates(tmp_path / "run", device="cuda", tensorboard=False)
    assert next(core.trainers["uav"].model.parameters()).is_cuda
    st = core.policy_states()["uav"]
    assert all(isinstance(v, np.ndarray) for v in st["state_dict"].values())


def test_cli_refuses_bad_torch_threads(capsys) -> None:
    from learner.__main__ import main
    assert main(["--local", "--torch-threads", "0", "--run-id", "x", "--runs-dir", "/nonexistent"]) == 2
    assert "--torch-threads" in capsys.readouterr().err
