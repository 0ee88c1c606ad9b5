"""experiments.ekf_error: per-episode EKF error of a firmware flight, from its log and trace."""
from __future__ import annotations

import json

import pytest

from experiments import ekf_error


def test_errors_are_taken_per_episode_while_it_runs(tmp_path, monkeypatch):
    (tmp_path / "sitl" / "logs").mkdir(parents=True)
    (tmp_path / "sitl" / "logs" / "00000001.BIN").write_bytes(b"")
    trace = [{"t": t / 10, "ep": 0 if t < 20 else 1, "state": "running" if t % 20 < 15 else "ended"} for t in range(40)]
    (tmp_path / "trace.jsonl").write_text("".join(json.dumps(r) + "\n" for r in trace))
    (tmp_path / "world.json").write_text(json.dumps({"results": [{"episode": 0, "success": True},
                                                                 {"episode": 1, "success": False}]}))
    truth = [(t / 100, 0.0, 0.0, 179.0) for t in range(400)]
    # episode 0 (0.0-1.4 s): 0.3 m east, heading -179 (2 deg off across the wrap); between
    # episodes (1.5-1.9 s) 50 m off, which must not count; episode 1 (2.0-3.4 s): 3 m north, 4 m east
    est = [(t / 100, *((0.0, 0.3) if t < 150 else (50.0, 0.0) if t < 200 else (3.0, 4.0)), -179.0) for t in range(400)]
    monkeypatch.setattr(ekf_error, "read_log", lambda path: (truth, est, {}))
    rows = ekf_error.episode_errors(tmp_path)
    assert [r["episode"] for r in rows] == [0, 1]
    assert rows[0]["max_position_error_m"] == pytest.approx(0.3)
    assert rows[0]["max_yaw_error_deg"] == pytest.approx(2.0)
    assert rows[1]["max_position_error_m"] == pytest.approx(5.0)
    assert (rows[0]["success"], rows[1]["success"]) == (True, False)
    s = ekf_error.summary(rows)
    assert s["episodes_over_1_m"] == 1 and s["worst_position_error_m"] == pytest.approx(5.0)


def test_a_folder_without_a_log_is_a_clear_error(tmp_path, capsys):
    assert ekf_error.main([str(tmp_path)]) == 2
    assert "no sitl/logs/*.BIN" in capsys.readouterr().err


def test_carry_over_tells_runs_of_failures_from_independent_ones():
    runs = ekf_error.carry_over([True, False, False, False, True, True, True, True])
    assert runs == {"fail_after_fail": pytest.approx(2 / 3), "fail_after_success": pytest.approx(1 / 4)}
    assert ekf_error.carry_over([True]) == {"fail_after_fail": None, "fail_after_success": None}
