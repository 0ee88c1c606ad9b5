import pytest

from minesar.sim import make_env
from minesar.sim.pilots import run_scripted_episode


@pytest.mark.parametrize("layout", ["original", "complex"])
@pytest.mark.parametrize("branch", [0, 1])
def test_scripted_pair_completes_the_task(layout, branch):
    env = make_env(layout, stage=2)
    res = run_scripted_episode(env, seed=11 + branch, options={"victim_branch": branch})
    assert res["success"] and not res["collided"], res
    assert env.ugv.x > env.layout.x_cross
