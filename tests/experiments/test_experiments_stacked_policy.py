"""The experiments that fly a policy outside minesar.eval keep what its UAV observes: a policy
trained on stacked frames (conftest's `stacked_policy`) runs there, on a layout it was not
trained on, instead of being refused for the width of one frame."""
import pytest

from experiments import collision_sites, plot_trajectories
from minesar.eval import load_agents


def test_collision_sites_runs_a_stacked_policy(stacked_policy):
    got = collision_sites.run(str(stacked_policy / "src"), "complex", episodes=2, near_m=0.5)
    assert [r["seed"] for r in got["rows"]] == [0, 1] and got["stage"] == 2


def test_trajectories_of_a_stacked_policy(stacked_policy):
    src = stacked_policy / "src"
    policies, stage = load_agents(src)
    ep = plot_trajectories.run_episode(policies, stage, "original", 0, 1, checkpoint=src)
    assert ep["branch"] == 1 and len(ep["trajectory"]["uav"]) > 10
    with pytest.raises(ValueError, match="obs shape"):   # without the checkpoint: one frame, refused
        plot_trajectories.run_episode(policies, stage, "original", 0, 1)
