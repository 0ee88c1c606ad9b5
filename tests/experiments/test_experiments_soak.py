"""The soak's RSS judgement (experiments.soak.rss_checks): what passes and fails the slope limits."""
from __future__ import annotations

import math

import numpy as np

from experiments.soak import common_slope, judge_rss, rss_checks


def _series(t0_s: float, minutes: float, base: float, mb_per_min: float, noise: float, seed: int) -> list:
    rng = np.random.default_rng(seed)
    t = np.arange(t0_s, t0_s + minutes * 60, 10.0)
    return [(float(x), float(base + mb_per_min * (x - t0_s) / 60 + rng.normal(0, noise))) for x in t]


def test_common_slope_takes_one_intercept_per_process():
    a = _series(0, 30, 400, 0.3, 0.0, 0)
    b = _series(1800, 30, 900, 0.3, 0.0, 1)      # restarted 500 MB higher: no growth between them
    k, se = common_slope([a, b])
    assert math.isclose(k, 0.3, rel_tol=1e-9) and se < 1e-6
    k_naive, _ = common_slope([a + b])           # one intercept would read the restart as growth
    assert k_naive > 5


def test_learner_check_fails_on_growth_and_passes_a_flat_sawtooth():
    flat = {"learner1": _series(0, 30, 450, 0.0, 20, 2), "learner2": _series(1800, 30, 470, 0.0, 20, 3),
            "actors": _series(0, 60, 270, 0.0, 0.5, 4)}
    checks = [(p, t) for p, t in rss_checks(flat, 10, 0.5, 0.2) if p is not None]
    assert [p for p, _ in checks] == [True, True], checks
    leak = dict(flat, learner1=_series(0, 30, 450, 1.0, 20, 2), learner2=_series(1800, 30, 470, 1.0, 20, 3))
    assert [p for p, t in rss_checks(leak, 10, 0.5, 0.2) if t.startswith("RSS learner:")] == [False]
    actor_leak = dict(flat, actors=_series(0, 60, 270, 0.3, 0.5, 4))
    assert [p for p, t in rss_checks(actor_leak, 10, 0.5, 0.2) if t.startswith("RSS actors:")] == [False]


def test_warm_up_is_left_out_of_each_process():
    # a 100 MB climb during each process's first 10 minutes, flat after: passes
    def climb(t0):
        return [(t, 350 + min(t - t0, 600) / 6) for t in np.arange(t0, t0 + 1800, 10.0)]
    rss = {"learner1": climb(0.0), "learner2": climb(1800.0), "actors": _series(0, 60, 270, 0.0, 0.1, 5)}
    assert all(p is not False for p, _ in rss_checks(rss, 10, 0.5, 0.2))
    assert any(p is False for p, _ in rss_checks(rss, 0, 0.5, 0.2))


def test_judge_rss_reads_a_soaks_csv(tmp_path, capsys):
    import argparse
    csv = tmp_path / "rss.csv"
    rows = ["process,t_s,rss_mb"] + [f"learner1,{t:.1f},{v:.2f}" for t, v in _series(0, 30, 450, 2.0, 5, 6)] \
        + [f"actors,{t:.1f},{v:.2f}" for t, v in _series(0, 30, 270, 0.0, 0.1, 7)]
    csv.write_text("\n".join(rows) + "\n")
    args = argparse.Namespace(warmup=10.0, max_learner_slope=0.5, max_actor_slope=0.2)
    assert judge_rss(csv, args) == 1
    assert "FAIL RSS learner" in capsys.readouterr().out
