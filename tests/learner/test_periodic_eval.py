"""The run evaluates itself while it trains: results in metrics.jsonl, the policies kept."""
from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from learner.config import EvalConfig, default_config
from learner.local import LocalTrainer
from learner.periodic_eval import PeriodicEvaluator
from minesar.eval import load_agents

torch.set_num_threads(1)


def small_config(**kw):
    cfg = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=512, batch_size=256, num_epoch=1, time_horizon=32,
                                     hidden_units=32, curiosity_enabled=False) for a, c in cfg.agents.items()}
    return dataclasses.replace(cfg, agents=agents, checkpoint_every=2, **kw)


@pytest.mark.timeout(240)
def test_periodic_evaluation_lands_in_the_metrics_and_keeps_the_policies_it_measured(tmp_path):
    cfg = small_config(max_steps=200_000)
    # promote at once, so the stage-2 evaluations start with the first updates
    cfg = dataclasses.replace(cfg, stage=dataclasses.replace(cfg.stage, window=256, threshold=-1e9, count=1),
                              evaluation=EvalConfig(every_steps=1024, episodes=3, layout="original", seed=7))
    run = tmp_path / "r"
    seen: list[int] = []

    def two_evaluations_back(m: dict) -> bool:
        if "eval/success_rate" in m:
            seen.append(m["eval/env_steps"])
        return len(seen) >= 2
    LocalTrainer(cfg, str(run), num_envs=4, workers=1, quiet=True).run(max_wall_s=200, until=two_evaluations_back)
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    evals = [r for r in rows if "eval/success_rate" in r]
    assert len(evals) >= 2, "two evaluations did not come back within the time budget"
    for r in evals:
        assert r["eval/episodes"] == 3 and r["eval/stage"] == 2
        assert 0.0 <= r["eval/success_rate"] <= 1.0
        assert r["eval/env_steps"] <= r["env_steps"]          # it measured weights the run had by then
        assert r["eval/env_steps"] >= 1024 and r["eval/version"] <= r["version"]
        pols, stage = load_agents(r["eval/policies"])       # the measured policies are a policy folder
        assert set(pols) == {"uav", "ugv"} and stage == 2
        assert all(p.policy_version == r["eval/version"] for p in pols.values())
    steps = [r["eval/env_steps"] for r in evals]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)  # one per interval, none twice


def test_an_evaluation_due_while_one_runs_waits_instead_of_piling_up(tmp_path):
    ev = PeriodicEvaluator(every_steps=100, episodes=1, layout="original", seed=0, from_stage=2, run_dir=tmp_path)
    try:
        assert not ev.due(150, stage=1)            # stage 1: the task is not the UGV's yet
        assert ev.due(150, stage=2) and not ev.due(99, stage=2)
        ev.busy = True                             # as if an evaluation were running
        assert not ev.submit({}, 1, 150, 1.0, 2) and ev.deferred == 1
        assert ev.next_at == 100                   # still due: the next update tries again
    finally:
        ev.busy = False
        ev.close()


def test_resumed_runs_schedule_the_next_evaluation_after_where_they_stopped(tmp_path):
    ev = PeriodicEvaluator(every_steps=100_000, episodes=1, layout="original", seed=0, from_stage=2,
                           run_dir=tmp_path, start_steps=1_234_567)
    try:
        assert ev.next_at == 1_300_000
    finally:
        ev.close()
