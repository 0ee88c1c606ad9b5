"""deploy.fly_ardupilot --restart-per-episode: episode k is a flight of its own on mine seed SEED+k,
and the flights read back as one flight's result (no firmware needed: ``fly`` is replaced)."""
from __future__ import annotations

from pathlib import Path

import pytest

from deploy import fly_ardupilot


def _flight(seed: int, success: bool | None, counts: dict | None = None) -> dict:
    world = None if success is None else {
        "layout": "original", "env": {"layout": "original"}, "stage": 1, "seed": seed, "episodes": 1,
        "counts": counts or {}, "physics_time_s": 50.0,
        "results": [{"episode": 0, "seed": seed, "success": success, "uav_arrived": success,
                     "collided": not success, "timeout": False, "time_s": 9.0}]}
    return {"layout": "original", "seed": seed, "episodes": 1, "speedup": 5.0, "tilt_guard": True,
            "disarm_on_crash": False, "thrust_to_weight": 4.0, "stand_target": "attitude", "wall_s": 15.0,
            "bridge": {"results": [] if success is None else [{"episode": 0, "success": success}],
                       "autopilot_reboots": {"uav": 1 if success is None else 0}},
            "world": world, "workdir": "w"}


def test_each_episode_is_a_fresh_one_episode_flight_on_its_own_seed(monkeypatch, tmp_path):
    calls = []

    def fake_fly(policy, layout, episodes, seed, workdir=None, log=print, **kw):
        calls.append((episodes, seed, Path(workdir).name, kw.get("speedup")))
        return _flight(seed, success=seed % 2 == 0)
    monkeypatch.setattr(fly_ardupilot, "fly", fake_fly)
    lines: list[str] = []
    out = fly_ardupilot.fly_fresh("p", "original", 4, seed=10, workdir=tmp_path, log=lines.append, speedup=5.0)
    assert calls == [(1, 10, "ep000", 5.0), (1, 11, "ep001", 5.0), (1, 12, "ep002", 5.0), (1, 13, "ep003", 5.0)]
    w = out["world"]
    assert [(r["episode"], r["seed"], r["success"]) for r in w["results"]] == \
        [(0, 10, True), (1, 11, False), (2, 12, True), (3, 13, False)]
    assert w["success_rate"] == 0.5 and out["bridge"]["success_rate"] == 0.5 and out["restart_per_episode"]
    assert out["seed"] == 10 and out["episodes"] == 4 and len(lines) == 4 and "2/4" in lines[-1]


def test_a_flight_that_never_started_counts_as_a_failed_episode_and_counts_add_up(tmp_path):
    flights = [_flight(0, True, {"sitl_restarted": 1}), _flight(1, None), _flight(2, True, {"sitl_restarted": 2})]
    out = fly_ardupilot.merge_flights(flights, tmp_path, 45.0)
    w = out["world"]
    assert w["episodes"] == 3 and w["success_rate"] == pytest.approx(2 / 3)
    assert w["results"][1] == {"episode": 1, "seed": 1, "success": False, "uav_arrived": False, "collided": False,
                               "timeout": False, "not_flown": True}
    assert w["counts"] == {"sitl_restarted": 3} and w["physics_time_s"] == 100.0
    assert out["bridge"]["episodes"] == 2 and out["bridge"]["autopilot_reboots"] == {"uav": 1}
    lo, hi = w["ci95"]
    assert lo < 2 / 3 < hi


def test_a_flight_that_fails_to_run_is_tried_once_more(monkeypatch, tmp_path):
    tries = []

    def flaky(policy, layout, episodes, seed, workdir=None, log=print, **kw):
        tries.append(Path(workdir).name)
        if len(tries) == 1:
            raise TimeoutError("no HEARTBEAT")
        return _flight(seed, True)
    monkeypatch.setattr(fly_ardupilot, "fly", flaky)
    out = fly_ardupilot.fly_fresh("p", "original", 1, workdir=tmp_path, log=lambda s: None)
    assert tries == ["ep000", "ep000-retry"] and out["world"]["success_rate"] == 1.0


def test_the_airframes_yaw_tune_is_flown_unless_asked_for_the_firmwares_defaults():
    quad = fly_ardupilot.airframe(4.0)
    tuned = fly_ardupilot.firmware_params(quad)
    assert {k: tuned[k] for k in fly_ardupilot.YAW_TUNE} == fly_ardupilot.YAW_TUNE
    assert tuned["MOT_THST_HOVER"] == 0.25 and tuned["FENCE_ENABLE"] == 0
    plain = fly_ardupilot.firmware_params(quad, yaw_tune=False)
    assert not set(fly_ardupilot.YAW_TUNE) & set(plain)
    assert fly_ardupilot.firmware_params(quad, extra={"ATC_RAT_YAW_P": 0.3})["ATC_RAT_YAW_P"] == 0.3
