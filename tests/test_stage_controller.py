"""Algorithm 1 traces for StageController."""
import pytest

from learner.stage import StageController


def test_promotion_after_count_good_windows():
    sc = StageController(window=100, threshold=10.0, count=3)
    for i in range(2):
        assert not sc.observe(100, [10.0, 12.0])
        assert (sc.stage, sc.counter) == (1, i + 1)
    sc.observe(60, [20.0])
    assert (sc.stage, sc.counter) == (1, 2)  # window not complete yet
    assert sc.observe(40, [0.0])             # mean (20 + 0) / 2 = 10 >= 10: third good window
    assert (sc.stage, sc.counter) == (2, 3)
    sc.observe(100, [-1e9])                  # stage 2 is permanent; the counter still tracks
    assert (sc.stage, sc.counter) == (2, 0)


def test_bad_window_resets_counter():
    sc = StageController(window=10, threshold=5.0, count=3)
    sc.observe(10, [6.0])
    sc.observe(10, [6.0])
    assert sc.counter == 2
    sc.observe(10, [6.0, 3.0])  # mean 4.5 < 5
    assert (sc.counter, sc.stage) == (0, 1)
    assert sc.last_window_mean == pytest.approx(4.5)


def test_window_without_episode_resets_counter():
    sc = StageController(window=10, threshold=5.0, count=3)
    sc.observe(10, [6.0])
    sc.observe(4, [])
    sc.observe(6, [])
    assert sc.counter == 0 and sc.last_window_mean is None and sc.windows_completed == 2


def test_observe_spanning_several_windows():
    sc = StageController(window=10, threshold=5.0, count=2)
    sc.observe(8, [])
    # 8 + 25 steps: closes window 1 (the call's returns are attributed here: good), then
    # windows 2 and 3 (no episode: reset), and leaves window 4 open with 3 steps, empty.
    sc.observe(25, [7.0])
    assert sc.windows_completed == 3 and sc.counter == 0 and sc.total_steps == 33
    sc.observe(2, [])
    assert sc.windows_completed == 3
    sc.observe(5, [9.0])   # closes window 4: good
    assert sc.counter == 1
    assert sc.observe(10, [5.0])  # second consecutive good window: stage 2
    assert sc.stage == 2


def test_single_stage_and_paper_defaults():
    assert StageController(single_stage=True).stage == 2
    sc = StageController()
    assert (sc.window, sc.threshold, sc.count, sc.stage) == (10000, 5000.0, 50, 1)
    for _ in range(49):
        sc.observe(10000, [5000.0])
    assert (sc.stage, sc.counter) == (1, 49)
    sc.observe(10000, [5000.0])
    assert sc.stage == 2


def test_state_round_trip_continues():
    sc = StageController(window=10, threshold=5.0, count=3)
    sc.observe(10, [6.0])
    sc.observe(10, [6.0])
    sc.observe(4, [8.0])
    other = StageController(window=10, threshold=5.0, count=3)
    other.load_state_dict(sc.state_dict())
    assert other.state_dict() == sc.state_dict()
    assert other.observe(6, []) and other.stage == 2  # 8.0 reported earlier counts for this window
    with pytest.raises(ValueError):
        sc.observe(-1, [])


def test_multi_window_returns_go_to_the_window_open_at_the_call():
    sc = StageController(window=10, threshold=5.0, count=1)
    sc.observe(8, [])
    assert sc.observe(25, [7.0])   # window 1 (steps 0-9) gets the 7.0 and is good
    assert sc.stage == 2 and sc.counter == 0  # windows 2 and 3 had no episode
