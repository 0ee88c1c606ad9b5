"""minesar.metrics: the one metrics.jsonl writer and reader (rules in its docstring)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from minesar.metrics import MetricsError, append_row, read_rows, to_jsonable


def test_rows_round_trip_in_order(tmp_path):
    f = tmp_path / "run" / "metrics.jsonl"
    for i in range(3):
        append_row(f, {"env_steps": i * 10, "wall_s": np.float32(0.5) * i, "n": np.int64(i)})
    rows = read_rows(f)
    assert [r["env_steps"] for r in rows] == [0, 10, 20]
    assert rows[2]["wall_s"] == 1.0 and type(rows[2]["n"]) is int
    assert read_rows(tmp_path / "run") == rows  # a run folder means its metrics.jsonl
    assert f.read_text().count("\n") == 3


def test_non_finite_values_are_written_as_null(tmp_path):
    f = tmp_path / "m.jsonl"
    append_row(f, {"a": float("nan"), "b": np.float64("inf"), "c": [1.0, -math.inf], "d": {"e": np.bool_(True)}})
    assert "NaN" not in f.read_text() and "Infinity" not in f.read_text()
    assert read_rows(f) == [{"a": None, "b": None, "c": [1.0, None], "d": {"e": True}}]
    assert to_jsonable((np.int32(3), 2.5)) == [3, 2.5]


def test_missing_and_empty_files(tmp_path):
    assert read_rows(tmp_path / "absent.jsonl") == []
    with pytest.raises(FileNotFoundError, match="absent.jsonl"):
        read_rows(tmp_path / "absent.jsonl", missing_ok=False)
    (tmp_path / "empty.jsonl").write_text("")
    assert read_rows(tmp_path / "empty.jsonl") == []
    (tmp_path / "blank.jsonl").write_text("\n\n  \n")
    assert read_rows(tmp_path / "blank.jsonl") == []


def test_a_cut_last_line_is_dropped(tmp_path):
    f = tmp_path / "m.jsonl"
    f.write_text('{"env_steps": 1}\n{"env_steps": 2}\n{"env_steps": 3, "wal')
    assert read_rows(f) == [{"env_steps": 1}, {"env_steps": 2}]
    f.write_text('{"env_steps": 1}\n{"env_steps": 2, "wal\n\n')  # cut, then blank lines
    assert read_rows(f) == [{"env_steps": 1}]
    f.write_text('{"env_steps": 1}\n{"env_steps": 2}')  # whole, only its newline missing
    assert read_rows(f) == [{"env_steps": 1}, {"env_steps": 2}]


def test_a_bad_line_before_the_last_is_an_error_naming_file_and_line(tmp_path):
    f = tmp_path / "m.jsonl"
    f.write_text('{"env_steps": 1}\n{"env_steps": 2, "wal\n{"env_steps": 3}\n')
    with pytest.raises(MetricsError, match=r"m\.jsonl: line 2 is not JSON .*only the last line may be cut"):
        read_rows(f)
    f.write_text('{"env_steps": 1}\n[1, 2]\n')
    with pytest.raises(MetricsError, match=r"line 2 is a JSON list, not an object"):
        read_rows(f)


def test_appending_after_a_cut_line_removes_it(tmp_path):
    f = tmp_path / "m.jsonl"
    f.write_text('{"env_steps": 1}\n{"env_steps": 2, "wal')  # a learner killed mid-write, then resumed
    append_row(f, {"env_steps": 3})
    assert f.read_text() == '{"env_steps": 1}\n{"env_steps": 3}\n'
    assert [r["env_steps"] for r in read_rows(f)] == [1, 3]
    f.write_text('{"env_steps": 1}')  # a whole row cut just before its newline is kept
    append_row(f, {"env_steps": 2})
    assert [r["env_steps"] for r in read_rows(f)] == [1, 2]
    f.write_text('{"env_st' + "x" * 10000)  # one long cut line, no newline at all
    append_row(f, {"env_steps": 5})
    assert f.read_text() == '{"env_steps": 5}\n'


def test_each_row_is_one_line(tmp_path):
    f = tmp_path / "m.jsonl"
    append_row(f, {"text": "a\nb", "nested": {"x": [1, 2]}})
    assert len(f.read_text().splitlines()) == 1
    assert json.loads(f.read_text()) == {"text": "a\nb", "nested": {"x": [1, 2]}}
