"""The four builtin worlds: `hard` and `hard-complex` load, validate, differ from their base worlds
only where they say, and are exploration-hard in the sense claimed: from the fork centre at the
start altitude the UAV's observation is the same whichever branch holds the victim."""
import pytest

from minesar.sim.layout import BUILTIN_LAYOUTS, LAYOUT_DIR, load_layout, validate
from minesar.sim.visibility import ForkViewer, branch_visible
from minesar.sim.world import MineWorld


def _fields(name: str) -> dict:
    d = load_layout(name).to_dict()
    d.pop("name")
    return d


def test_four_builtins_load_and_validate():
    assert set(BUILTIN_LAYOUTS) >= {"original", "complex", "hard", "hard-complex"}
    for name in BUILTIN_LAYOUTS:
        lay = load_layout(name)
        assert lay.name == name
        assert validate(lay) == lay
        w = MineWorld(lay)
        assert w.inside(*lay.uav_start[:2]) and w.inside(*lay.ugv_start)
        for b in (0, 1):
            assert w.inside(*lay.victim_position(b))


@pytest.mark.parametrize("hard,base", [("hard", "original"), ("hard-complex", "complex")])
def test_hard_worlds_differ_from_their_base_only_in_start_altitude(hard, base):
    h, b = _fields(hard), _fields(base)
    diff = {k for k in h if h[k] != b[k]}
    assert diff == {"uav_start"}
    assert h["uav_start"][:2] == b["uav_start"][:2]
    assert h["uav_start"][2] < b["uav_start"][2]


def test_hard_is_the_ablation_layout_of_the_committed_runs():
    """docs/results/stage1/README.md's low-start ablation ran on ablation-low-start.yaml: `hard` is it."""
    assert _fields("hard") == _fields(str(LAYOUT_DIR / "ablation-low-start.yaml"))


@pytest.mark.parametrize("name", ["hard", "hard-complex"])
def test_branch_cannot_be_told_from_fork_centre_at_start_altitude(name):
    assert branch_visible(name) == []  # identical observations at every yaw (2 degree steps)


@pytest.mark.parametrize("name", ["original", "complex"])
def test_branch_can_be_told_in_the_paper_worlds(name):
    """The contrast (and a check that the probe can see at all): at 2 m some yaw tells them apart."""
    seen = branch_visible(name)
    assert seen
    fv = ForkViewer(name)
    a, b = fv.view(2.0, seen[0], 0), fv.view(2.0, seen[0], 1)
    from minesar.sim.spec import UAV_OBS_SLICES
    sl = UAV_OBS_SLICES["down_victim"]
    assert a[sl].any() or b[sl].any()  # a down beam flags the victim


def test_hard_start_is_below_the_seeing_altitude_with_margin():
    fv = ForkViewer("hard")
    alt = fv.layout.uav_start[2]
    assert fv.telling_yaws(alt + 0.05) == []    # a little margin: blind up to ~1.58 m (docs/world.md)
    assert fv.telling_yaws(2.0) != []           # at original's altitude it sees
