"""experiments.ardupilot_gap's bookkeeping: results merge into the file as it is, columns by variant."""
from __future__ import annotations

import json

from experiments.ardupilot_gap import merge_result, table, variant_key


def test_a_result_merges_into_what_another_run_wrote_meanwhile(tmp_path):
    out = tmp_path / "ardupilot.json"
    stale = merge_result(out, "m/original", "eval", {"success_rate": 1.0}, "first")
    merge_result(out, "m/complex", "ardupilot", {"success_rate": 0.5}, "second")  # another invocation
    merge_result(out, "m/original", "ardupilot", {"success_rate": 0.7}, stale["command"])
    runs = json.loads(out.read_text())["runs"]
    assert runs == {"m/original": {"eval": {"success_rate": 1.0}, "ardupilot": {"success_rate": 0.7}},
                    "m/complex": {"ardupilot": {"success_rate": 0.5}}}


def test_each_harness_variant_has_its_own_column():
    assert variant_key([], 4.0) == "ardupilot"
    assert variant_key([], 4.0, disarm_on_crash=True) == "ardupilot-disarm"
    assert variant_key(["ATC_RAT_RLL_P=0.2"], 2.0) == "ardupilot-tw2-tuned"
    assert variant_key([], 4.0, yaw_tune=False) == "ardupilot-yaw-defaults"
    data = {"runs": {"m/original": {"eval": {"success_rate": 1.0}, "ardupilot": {"success_rate": 0.7, "episodes": 50},
                                    "ardupilot-disarm": {"success_rate": 0.2}}}}
    text = table(data)
    assert "| m | original | 50 | 100 % | - | 70 % | +30 points | 20 % | +80 points |" in text
    assert "crashed UAV disarmed" in text.splitlines()[0]


def test_one_flight_per_episode_is_a_column_of_its_own():
    assert variant_key([], 4.0, restart_per_episode=True) == "ardupilot-fresh"
    assert variant_key(["ATC_RAT_YAW_P=0.6"], 4.0, restart_per_episode=True) == "ardupilot-tuned-fresh"
    text = table({"runs": {"m/original": {"eval": {"success_rate": 1.0},
                                          "ardupilot-fresh": {"success_rate": 0.9, "episodes": 50}}}})
    assert "one flight per episode" in text.splitlines()[0] and "| 90 % | +10 points |" in text


def test_the_table_can_show_only_the_columns_asked_for():
    data = {"runs": {"m/original": {"eval": {"success_rate": 1.0}, "ardupilot": {"success_rate": 0.9, "episodes": 50},
                                    "ardupilot-disarm": {"success_rate": 0.2}, "ardupilot-fresh": {"success_rate": 1.0}}}}
    text = table(data, ["ardupilot-fresh"])
    assert "disarmed" not in text and "one flight per episode" in text
    assert "| m | original | 50 | 100 % | - | 90 % | +10 points | 100 % | +0 points |" in text


def test_the_simulators_vehicle_randomised_eval_is_a_column_beside_the_firmware():
    text = table({"runs": {"m/complex": {"eval": {"success_rate": 1.0}, "ardupilot": {"success_rate": 0.7, "episodes": 50},
                                         "eval-vehicle": {"success_rate": 0.8, "episodes": 200}}}})
    assert "vehicle randomised" in text.splitlines()[0] and "| 70 % | +30 points | 80 % | +20 points |" in text


def test_the_flight_tables_in_docs_are_what_the_generator_makes_of_the_committed_json(tmp_path):
    from pathlib import Path

    from experiments.ardupilot_gap import write_docs
    root = Path(__file__).resolve().parents[2]
    doc = root / "docs" / "deploy.md"
    copy = tmp_path / "deploy.md"
    copy.write_text(doc.read_text())
    write_docs(copy, json.loads((root / "docs" / "results" / "ardupilot" / "ardupilot.json").read_text()))
    assert copy.read_text() == doc.read_text(), \
        "regenerate: python -m experiments.ardupilot_gap --table docs/results/ardupilot/ardupilot.json --docs docs/deploy.md"
