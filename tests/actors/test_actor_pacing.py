"""An actor collects at most one budget of env steps per policy version (actors/pacing.py)."""
from __future__ import annotations

import pytest

from actors.__main__ import build_parser, main
from actors.pacing import VersionPacer, fleet_share, stage_progress


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_waits_once_the_versions_budget_is_spent_and_not_before():
    clock = Clock()
    p = VersionPacer(budget=1024, patience_s=30.0, clock=clock)
    assert not p.should_wait(3, 0)          # first sight of version 3: its budget starts here
    assert not p.should_wait(3, 512)
    assert not p.should_wait(3, 1023)
    assert p.should_wait(3, 1024)           # spent
    clock.t += 5.0
    assert p.should_wait(3, 1024)           # still waiting, patience left
    assert (p.waits, p.timeouts) == (1, 0)
    assert not p.should_wait(4, 1024)       # new weights: a fresh budget from this step
    assert p.waited_s == pytest.approx(5.0)
    assert not p.should_wait(4, 2047) and p.should_wait(4, 2048)
    assert p.waits == 2


def test_patience_runs_out_and_the_actor_goes_on_with_a_new_budget():
    clock = Clock()
    p = VersionPacer(budget=100, patience_s=10.0, clock=clock)
    p.should_wait(1, 0)
    assert p.should_wait(1, 100)
    clock.t += 9.9
    assert p.should_wait(1, 100)
    clock.t += 0.2
    assert not p.should_wait(1, 100)        # a lost weights message cannot stall the actor forever
    assert (p.waits, p.timeouts) == (1, 1) and p.waited_s == pytest.approx(10.1)
    assert not p.should_wait(1, 199) and p.should_wait(1, 200)  # the new budget counts from 100


def test_a_lower_version_after_a_learner_restart_is_new_weights_too():
    p = VersionPacer(budget=10, clock=Clock())
    p.should_wait(50, 0)
    assert p.should_wait(50, 10)
    assert not p.should_wait(49, 10)        # resumed from an older checkpoint: adopt and go on


def test_the_stage_switch_on_the_same_version_is_new_weights():
    p = VersionPacer(budget=10, clock=Clock())
    p.should_wait((7, 1), 0)
    assert p.should_wait((7, 1), 10)
    assert not p.should_wait((7, 2), 10)    # Algorithm 1 promoted: same version, stage 2


def test_zero_budget_never_waits_and_bad_values_are_refused():
    p = VersionPacer(budget=0, clock=Clock())
    assert not any(p.should_wait(1, n) for n in (0, 10**6, 10**9))
    with pytest.raises(ValueError, match="budget"):
        VersionPacer(budget=-1)
    with pytest.raises(ValueError, match="patience_s"):
        VersionPacer(budget=10, patience_s=0)


def test_the_fleet_shares_one_budget_and_no_actor_goes_below_one_collect():
    assert fleet_share(6144, 1, 512) == 6144
    assert fleet_share(6144, 2, 512) == 3072
    assert fleet_share(6144, 5, 512) == 1229          # rounded up: the fleet never gets less
    assert fleet_share(6144, 64, 512) == 512          # one collect is the least an actor can do
    assert fleet_share(6144, 0, 512) == 6144          # before its own token is seen
    assert fleet_share(0, 3, 512) == 0                # no limit stays no limit


def test_cli_flags_and_refusals(capsys):
    args = build_parser().parse_args(["--run-id", "r", "--fleet-steps-per-version", "2048", "--pace-patience", "5",
                                      "--fleet-actors", "4"])
    assert (args.fleet_steps_per_version, args.pace_patience, args.fleet_actors) == (2048, 5.0, 4)
    assert build_parser().parse_args(["--run-id", "r"]).fleet_steps_per_version is None  # the learner's pace
    assert main(["--run-id", "r", "--fleet-steps-per-version", "-1"]) == 2
    assert "--fleet-steps-per-version" in capsys.readouterr().err
    assert main(["--run-id", "r", "--num-actors", "3", "--fleet-actors", "2"]) == 2
    assert "fewer than this machine's --num-actors 3" in capsys.readouterr().err


def test_stage_two_counts_the_agent_the_learner_is_short_of():
    # stage 2 early on: the UAV arrives in a few seconds and sends nothing more while the untrained
    # UGV drives to the time limit; the learner updates only once both have a buffer (learner.core.ready)
    assert stage_progress({"uav": 900, "ugv": 5000}, 2) == 900
    assert stage_progress({"uav": 900, "ugv": 5000}, 1) == 900
    assert stage_progress({"uav": 7000, "ugv": 0}, 1) == 7000    # stage 1: the UGV does not train
    clock = Clock()
    p = VersionPacer(budget=6144, patience_s=30.0, clock=clock)
    sent = {"uav": 0, "ugv": 0}
    p.should_wait(7, stage_progress(sent, 2))
    for _ in range(60):                       # 60 collects of 512 env steps: 30,720 env steps, 6,000 UAV
        sent["uav"] += 100                    # the UAV flies 100 of each 512
        sent["ugv"] += 512
        assert not p.should_wait(7, stage_progress(sent, 2)), sent   # the learner still needs UAV samples
    assert p.waits == 0
    sent["uav"] += 200
    assert p.should_wait(7, stage_progress(sent, 2))   # 6,200 UAV samples: now a version's worth
