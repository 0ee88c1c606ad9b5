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


def test_constructor_limits_and_fresh_state():
    from learner.stage import StageController
    StageController(window=1, count=1)                       # the smallest legal controller
    for w, c in ((0, 5), (5, 0), (0, 0)):
        with pytest.raises(ValueError, match=f"window={w} and count={c} must be >= 1"):
            StageController(window=w, count=c)
    sc = StageController(window=10, threshold=5.0, count=3)
    assert sc.state_dict() == {"window": 10, "threshold": 5.0, "count": 3, "single_stage": False, "stage": 1,
                               "counter": 0, "window_steps": 0, "ret_sum": 0.0, "ret_n": 0,
                               "windows_completed": 0, "last_window_mean": None, "total_steps": 0}
    assert StageController(single_stage=True).state_dict()["single_stage"] is True


def test_observe_edges():
    from learner.stage import StageController
    sc = StageController(window=1, threshold=5.0, count=2)
    sc.observe(0, [])                                        # zero steps is fine and changes nothing
    assert sc.state_dict()["windows_completed"] == 0
    sc.observe(1, [6.0])                                     # one step closes a window of one
    assert sc.counter == 1 and sc.state_dict()["window_steps"] == 0 and sc.state_dict()["ret_sum"] == 0.0
    with pytest.raises(ValueError, match="observe: uav_env_steps=-1 < 0"):
        sc.observe(-1, [])
    sc2 = StageController(window=4, threshold=5.0, count=9)
    sc2.observe(4, [1.0])
    sc2.observe(2, [])
    assert sc2.state_dict()["window_steps"] == 2 and sc2.total_steps == 6


def test_load_state_dict_clamps_and_defaults():
    from learner.stage import StageController
    src = StageController(window=10, threshold=5.0, count=3)
    st = src.state_dict()
    st["window_steps"] = 25                                  # from a run with a longer window
    st.pop("total_steps")                                    # an older checkpoint
    dst = StageController(window=10, threshold=5.0, count=3)
    dst.load_state_dict(st)
    assert dst.state_dict()["window_steps"] == 9 and dst.total_steps == 0 and dst.last_window_mean is None
    single = StageController(window=10, count=3, single_stage=True)
    single.load_state_dict(src.state_dict())                 # a stage-1 state into a single-stage run
    assert single.stage == 2
    st = src.state_dict()
    st["last_window_mean"] = 7
    dst.load_state_dict(st)
    assert dst.last_window_mean == 7.0 and isinstance(dst.last_window_mean, float)
