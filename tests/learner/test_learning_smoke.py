"""A short real training run through the env: the UAV's return must improve measurably.

Easy setting: the original layout without obstacles. The first updates crash almost every
episode (return about -7000); within well under a minute PPO2-ICM learns to stop crashing.
"""
import json

import pytest
import torch

from learner.config import default_config
from learner.local import LocalTrainer
from minesar.sim.env_config import EnvConfig
from minesar.sim.layout import load_layout

torch.set_num_threads(1)


@pytest.mark.timeout(200)
def test_uav_return_improves_in_under_a_minute(tmp_path):
    """It stops as soon as it has clearly learned (well under a minute on an idle machine). The
    budget is env steps (160 k, 39 updates); the wall clock only guards a starved machine, where
    a 45 s budget once left too few updates to learn in."""
    cfg = default_config()
    import dataclasses
    # the original tunnel without obstacles, as a layout the env config carries whole
    empty = dataclasses.replace(load_layout("original"), name="original-empty", obstacles=())
    cfg = dataclasses.replace(cfg, max_steps=400_000, stop_at_steps=160_000, seed=1,
                              stage=dataclasses.replace(cfg.stage, promote=False),
                              env=EnvConfig(layout="original-empty", layout_spec=empty.to_dict()).validate())
    run = tmp_path / "smoke"
    t = LocalTrainer(cfg, str(run), num_envs=8, workers=2, quiet=True)
    recent: list[tuple[float, float]] = []

    def learned(m: dict) -> bool:  # stop as soon as the last four updates are clearly better than the start
        if m["uav/mean_return"] is not None:
            recent.append((m["uav/mean_return"], m["uav/collision_rate"]))
        if len(recent) < 8:
            return False
        r0, c0 = (sum(x[i] for x in recent[:3]) / 3 for i in (0, 1))
        r1, c1 = (sum(x[i] for x in recent[-4:]) / 4 for i in (0, 1))
        return r1 > r0 + 3000 and c1 < c0 - 0.3
    t.run(max_wall_s=150, until=learned)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    rets = [m["uav/mean_return"] for m in lines if m["uav/mean_return"] is not None]
    cols = [m["uav/collision_rate"] for m in lines if m["uav/collision_rate"] is not None]
    assert len(rets) >= 8, f"only {len(rets)} updates in the time budget"
    first, last = sum(rets[:3]) / 3, sum(rets[-4:]) / 4
    assert first < -5000, first                      # it starts by crashing
    assert last > first + 2000, (first, last, rets)  # and learns not to
    assert sum(cols[-4:]) / 4 < sum(cols[:3]) / 3 - 0.15     # fewer crashes
