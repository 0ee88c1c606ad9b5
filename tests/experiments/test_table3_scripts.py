"""Table III tooling on synthetic result files: experiments.table3 computes means and spreads over
seeds from the eval JSONs alone and rewrites only the README's marker block; run_table3 plans
the protocol and skips what exists; train_sac says clearly when SB3 is missing; the figure
scripts draw from metrics files. All fast: no training, no evaluation."""
import json
import sys
from pathlib import Path

import pytest

import experiments.plot_table3 as plot_table3
import experiments.run_table3 as run_table3
import experiments.table3 as table3
import experiments.train_sac as train_sac


def _eval(folder: Path, run: str, layout: str, stage: int, success: float, n: int = 1000) -> None:
    from minesar.stats import wilson_interval
    k = round(success * n)
    (folder / f"{run}.{layout}.stage{stage}.json").write_text(json.dumps({
        "checkpoint": f"runs/t3-{run}", "layout": layout, "stage": stage, "episodes": n, "seed": 0,
        "success_rate": k / n, "ci95": list(wilson_interval(k, n)), "uav_arrival_rate": k / n,
        "collision_rate": 0.0, "timeout_rate": 1 - k / n, "mean_episode_s": 10.0, "mean_uav_return": 0.0,
        "wall_s": 5.0}))


def _run(folder: Path, run: str, steps: int, wall: float, stage: int = 2) -> None:
    (folder / f"{run}.run.json").write_text(json.dumps({
        "run": run, "budget_minutes": 10, "env_steps": steps, "wall_s": wall, "stage_reached": stage,
        "stage2_at_env_steps": 800_000 if stage == 2 else None}))


@pytest.fixture
def results(tmp_path):
    d = tmp_path / "table3"
    d.mkdir()
    for s, (orig, cx) in enumerate([(1.0, 0.20), (0.90, 0.40), (0.95, 0.30)]):
        _run(d, f"icm-original-s{s}", 2_000_000 + s, 600.0)
        _eval(d, f"icm-original-s{s}", "original", 2, orig)
        _eval(d, f"icm-original-s{s}", "complex", 2, cx)
        _eval(d, f"icm-original-s{s}", "original", 1, 1.0)
    for s, v in enumerate([0.0, 0.5]):
        _run(d, f"noicm-hard-s{s}", 3_000_000, 600.0, stage=1)
        _eval(d, f"noicm-hard-s{s}", "hard", 2, v)
    _run(d, "sac-original-s0", 40_000, 600.0, stage=1)
    _eval(d, "sac-original-s0", "original", 1, 0.0)
    (d / "unrelated.json").write_text("{}")   # other files are ignored
    return d


def test_table3_means_and_spreads(results):
    t3 = table3
    res = t3.load_results(results)
    c = t3.cell(res, "icm", "original", "original", 2)
    assert c.n == 3 and c.mean == pytest.approx(0.95) and (c.lo, c.hi) == (0.90, 1.0)
    assert c.std == pytest.approx(0.05)
    cx = t3.cell(res, "icm", "original", "complex", 2)
    assert cx.mean == pytest.approx(0.30) and (cx.lo, cx.hi) == pytest.approx((0.20, 0.40))
    assert t3.fmt(c) == "**95.0%** (90.0–100.0), n=3"
    assert t3.fmt(cx) == "**30.0%** (20.0–40.0), n=3"
    assert t3.fmt(t3.cell(res, "noicm", "hard", "hard", 2)) == "**25.0%** (0.0–50.0), n=2"
    one = t3.fmt(t3.cell(res, "sac", "original", "original", 1))
    assert one.startswith("0.0% [0.0–0.4]") and one.endswith("n=1")        # one seed: its CI
    assert t3.fmt(t3.cell(res, "icm", "hard", "hard", 2)) == "—"


def test_table3_markdown_and_readme_block(results, tmp_path):
    t3 = table3
    readme = tmp_path / "README.md"
    readme.write_text(f"# X\nbefore\n{t3.BEGIN}\nold table\n{t3.END}\nafter\n")
    out = tmp_path / "table3.md"
    assert t3.main(["--results", str(results), "--out", str(out), "--readme", str(readme)]) == 0
    md = out.read_text()
    assert "**95.0%** (90.0–100.0), n=3" in md and "**30.0%** (20.0–40.0), n=3" in md
    assert "2.00 M–2.00 M" in md and "10 min of wall clock per run" in md
    assert "s0: 100.0%, s1: 90.0%, s2: 95.0%" in md                      # per-seed values in the detail
    assert "5.0 pp" in md                                                 # the std over seeds
    assert "no UGV policy" in md                                          # SAC in the task table
    text = readme.read_text()
    assert text.startswith("# X\nbefore\n") and text.endswith("after\n") and "old table" not in text
    assert "**95.0%** (90.0–100.0), n=3" in text and "89.1% / 67.6%" in text
    assert t3.main(["--results", str(results), "--out", str(out), "--readme", str(readme)]) == 0
    assert readme.read_text() == text                                     # idempotent


def test_table3_refuses_missing_markers_and_bad_json(results, tmp_path):
    t3 = table3
    bare = tmp_path / "R.md"
    bare.write_text("no markers")
    assert t3.main(["--results", str(results), "--out", str(tmp_path / "o.md"), "--readme", str(bare)]) == 2
    (results / "icm-original-s0.complex.stage1.json").write_text("{broken")
    assert t3.main(["--results", str(results), "--out", str(tmp_path / "o.md")]) == 2


def test_run_table3_plan_and_resume_skips(tmp_path, capsys):
    rt = run_table3
    args = rt.build_parser().parse_args([])
    plan = rt.plan(args)
    assert len(plan) == 2 * (3 + 3 + 1 + 1)
    assert plan[:4] == [("icm", "original", 0), ("noicm", "original", 0), ("sac", "original", 0),
                        ("single", "original", 0)]
    args = rt.build_parser().parse_args(["--seeds", "icm=5", "--methods", "icm", "--worlds", "hard"])
    assert [s for _, _, s in rt.plan(args)] == [0, 1, 2, 3, 4]
    out = tmp_path / "out"
    out.mkdir()
    _run(out, "icm-hard-s0", 10, 1.0)
    for lay in ("hard", "hard-complex"):
        for st in (1, 2):
            _eval(out, "icm-hard-s0", lay, st, 1.0)
    assert rt.main(["--methods", "icm", "--worlds", "hard", "--seeds", "icm=1", "--out", str(out),
                    "--runs-dir", str(tmp_path / "runs")]) == 0   # everything exists: nothing runs
    log = capsys.readouterr().out
    assert log.count("[skip]") == 5 and "$ " not in log
    assert rt.main(["--worlds", "nowhere"]) == 2


def test_run_table3_summarise_metrics():
    rt = run_table3
    rows = [{"env_steps": 10, "wall_s": 1.0, "stage": 1}, {"env_steps": 20, "wall_s": 2.0, "stage": 2},
            {"env_steps": 30, "wall_s": 3.0, "stage": 2}]
    s = rt.summarise(rows)
    assert s == {"env_steps": 30, "wall_s": 3.0, "updates": 3, "stage_reached": 2, "stage2_at_env_steps": 20,
                 "stage2_at_wall_s": 2.0}


def test_train_sac_says_when_sb3_is_missing(monkeypatch, capsys):
    sac = train_sac
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)   # import fails as if not installed
    with pytest.raises(SystemExit) as e:
        sac.require_sb3()
    assert e.value.code == 2
    assert "pip install -e '.[bench]'" in capsys.readouterr().err


def _metrics(path: Path, n: int, stage2_from: int | None, ret0: float, ugv: bool = True) -> None:
    rows = []
    for i in range(n):
        st = 2 if stage2_from is not None and i >= stage2_from else 1
        rows.append({"env_steps": 4096 * (i + 1), "wall_s": 2.0 * (i + 1), "stage": st,
                     "uav/episodes": 5, "uav/mean_return": ret0 + 100 * i, "uav/arrival_rate": 0.5,
                     "ugv/episodes": 5 if (st == 2 and ugv) else 0,
                     "ugv/mean_return": -1000 + 50 * i if (st == 2 and ugv) else None})
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")


def test_plot_table3_bands_and_figures(tmp_path):
    pt = plot_table3
    d = tmp_path / "t3"
    d.mkdir()
    _metrics(d / "icm-original-s0.metrics.jsonl", 30, 20, 0.0)
    _metrics(d / "icm-original-s1.metrics.jsonl", 25, 15, 1000.0)
    _metrics(d / "noicm-original-s0.metrics.jsonl", 30, None, -500.0)
    _metrics(d / "sac-original-s0.metrics.jsonl", 3, None, -7000.0, ugv=False)
    _metrics(d / "single-original-s0.metrics.jsonl", 30, 0, 0.0)
    curves = pt.collect(d, "uav", smooth=1)
    grid, mean, lo, hi = pt.band(curves[("icm", "original")], "steps")
    assert grid[-1] == 25 * 4096                                          # ends with the shortest seed
    assert mean[0] == pytest.approx(500.0) and lo[0] == pytest.approx(0.0) and hi[0] == pytest.approx(1000.0)
    assert curves[("icm", "original")][0]["promoted"] == (21 * 4096, 42.0)
    assert curves[("single", "original")][0]["promoted"] is None          # stage 2 from the start
    assert pt.main(["--results", str(d), "--out-dir", str(tmp_path / "png")]) == 0
    for f in ("fig4_uav_reward.png", "fig5_two_stage_vs_simultaneous.png"):
        assert (tmp_path / "png" / f).stat().st_size > 10_000


def test_committed_table3_is_what_the_generator_makes_of_the_committed_json():
    """README.md's Table III block and docs/results/table3/table3.md, regenerated from
    docs/results/table3/*.json by experiments.table3, are byte for byte what is committed."""
    root = Path(__file__).resolve().parents[2]
    res = table3.load_results(root / "docs" / "results" / "table3")
    assert len(res.evals) >= 60 and len(res.runs) >= 16
    readme = (root / "README.md").read_text()
    i, j = readme.index(table3.BEGIN), readme.index(table3.END) + len(table3.END)
    assert readme[i:j] == table3.readme_block(res, table3.load_recipe(root / "docs" / "results" / "recipe"))
    assert (root / "docs" / "results" / "table3" / "table3.md").read_text() == table3.table3_markdown(res, "docs/results/table3")


def test_a_recipe_run_never_promoted_counts_no_task_success():
    """Its minesar.eval figure is the UAV's arrival (a stage-1 checkpoint has no UGV policy)."""
    from experiments.table3 import recipe_cells
    final = {lay: {"success_rate": 0.475, "ci95": [0.44, 0.51], "episodes": 1000} for lay in ("original", "complex")}
    runs = [{"variant": "no-icm", "seed": 0, "stage": 1, "final": final},
            {"variant": "no-icm", "seed": 1, "stage": 2, "final": final}]
    cells = recipe_cells(runs, "no-icm", ["original"])
    assert cells[0].startswith("**23.8%** (0.0–47.5), n=2")
