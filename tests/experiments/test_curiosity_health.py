"""experiments.curiosity_health: the marks it reads, and the committed table is its JSON's."""
import json

from experiments import curiosity_health as ch


def _write_run(path, rows):
    path.mkdir(parents=True)
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_marks_are_the_first_icm_row_at_or_past_each_mark(tmp_path):
    rows = [{"env_steps": 10_000, "stage": 1}]  # a row without ICM stats is skipped
    rows += [{"env_steps": s, "uav/icm_forward_loss": 1.0 / s, "uav/icm_inverse_loss": 0.5 if s < 300_000 else 0.0,
              "uav/intrinsic_reward_mean": 0.0, "uav/extrinsic_reward_mean": 1.0,
              "uav/advantage_std_curiosity": 0.1, "uav/advantage_std_extrinsic": 1.0}
             for s in range(40_000, 1_200_000, 40_000)]
    _write_run(tmp_path / "r", rows)
    marks = ch.health(tmp_path / "r")["marks"]
    assert [m["env_steps"] for m in marks] == [80_000, 280_000, 520_000, 1_000_000]  # 2 M and 2.9 M: past the end
    assert marks[1]["inverse_loss"] == 0.5 and marks[2]["inverse_loss"] == 0.0
    assert marks[0]["curiosity_share"] == 0.1
    lines = ch.table({"runs": {"r": {"marks": marks}}})
    row = next(line for line in lines if line.startswith("| r |"))
    assert "1.3e-05 / 0.500, 10 %" in row  # 1 / 80,000 and row.endswith("| — | — |")


def test_run_names_of_committed_metrics_files(tmp_path):
    assert ch.run_name(tmp_path / "table3" / "icm-original-s0.metrics.jsonl", tmp_path) == "table3/icm-original-s0"
    assert ch.run_name(tmp_path / "recipe-s0", tmp_path) == "recipe-s0"


def test_committed_table_is_generated_from_the_committed_json():
    data = json.loads(ch.OUT_JSON.read_text())
    assert ch.OUT_MD.read_text() == "\n".join(ch.table(data)) + "\n"
