"""experiments.snapshot_average: the average is of the snapshots' weights, the rest is the final's."""
import numpy as np
import pytest
import torch

from experiments import snapshot_average
from minesar.nn.networks import ActorCritic
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.policy import load_policy, save_policy
from minesar.sim.spec import ACTION_SPECS, OBS_DIM

torch.set_num_threads(1)


def write_run(root, versions):
    """A run folder with one snapshot per version (weights seeded by it) and a final policy."""
    for i, folder in enumerate([f"evals/v{v:06d}" for v in versions] + ["policies"]):
        for agent in ("uav", "ugv"):
            torch.manual_seed(i)
            model = ActorCritic(OBS_DIM[agent], ACTION_SPECS[agent], hidden=16)
            rms = RunningMeanStd(OBS_DIM[agent])
            rms.update(np.full((4, OBS_DIM[agent]), float(i)))
            save_policy(root / folder / f"{agent}.pt", agent, model, rms, policy_version=i, stage=2)
    return root


def test_average_is_the_mean_of_the_last_snapshots_with_the_final_normaliser(tmp_path):
    run = write_run(tmp_path / "r", [10, 20, 30])
    folders = snapshot_average.snapshots(run, 2)
    assert [f.name for f in folders] == ["v000020", "v000030"]
    state = snapshot_average.average_policies(folders, run / "policies", "uav")
    a, b = (load_policy(f / "uav.pt", "uav") for f in folders)
    final = load_policy(run / "policies" / "uav.pt", "uav")
    for name, value in state["state_dict"].items():
        want = (a.model.state_dict()[name].numpy() + b.model.state_dict()[name].numpy()) / 2
        assert np.allclose(value, want)
    assert np.array_equal(state["normalizer"]["mean"], final.normalizer.mean)
    assert state["policy_version"] == final.policy_version and state["metadata"]["averaged"] == ["v000020", "v000030"]


def test_too_few_snapshots_is_a_clear_error(tmp_path):
    run = write_run(tmp_path / "r", [10])
    with pytest.raises(ValueError, match="1 periodic-evaluation snapshots.*--last asks for 3"):
        snapshot_average.snapshots(run, 3)


def test_table_counts_the_goal_on_complex():
    rows = [{"run": "a", "snapshots": ["v1"], "final_complex": 0.9, "averaged_complex": 0.5},
            {"run": "b", "snapshots": ["v1"], "final_complex": 0.4, "averaged_complex": 0.86}]
    md = snapshot_average.render(rows)
    assert "the final policies 1 of 2, the averages 1 of 2" in md and "| a | v1 | 90.0% | 50.0% | -40.0 points |" in md
