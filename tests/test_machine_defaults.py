"""Process-layout defaults follow the machine's cores (minesar.machine) and reach the CLIs."""
from minesar.machine import default_layout


def test_default_layout_leaves_a_core_to_the_learner() -> None:
    assert default_layout(1) == (1, 16)
    assert default_layout(2) == (1, 16)   # measured fastest on 2 cores: 1 x 16
    assert default_layout(8) == (7, 8)
    procs, envs = default_layout()
    assert procs >= 1 and envs in (8, 16)


def test_cli_defaults_come_from_the_machine() -> None:
    from actors.__main__ import build_parser as actors_parser
    from learner.__main__ import build_parser as learner_parser
    procs, envs = default_layout()
    a = actors_parser().parse_args(["--run-id", "x"])
    assert (a.num_actors, a.envs_per_actor) == (procs, envs)
    lr = learner_parser().parse_args([])
    assert (lr.workers, lr.envs) == (procs, procs * envs)
