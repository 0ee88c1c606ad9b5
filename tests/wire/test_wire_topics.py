"""minesar.wire.topics: key expressions, id validation, parsing."""
from __future__ import annotations

import pytest

from minesar.wire import WireError
from minesar.wire import topics as T


def test_keys_and_parsing():
    assert T.traj_key("r1", "uav", "actor-3") == "minesar/r1/traj/uav/actor-3"
    assert T.traj_sub_key("r1") == "minesar/r1/traj/*/*"
    assert T.traj_sub_key("r1", "ugv") == "minesar/r1/traj/ugv/*"
    assert T.weights_key("r1") == "minesar/r1/weights"
    assert T.stats_key("r1", "a.b_c") == "minesar/r1/stats/a.b_c"
    assert T.stats_sub_key("r1") == "minesar/r1/stats/*"
    assert T.alive_key("r1", "a") == "minesar/r1/alive/a"
    assert T.alive_sub_key("r1") == "minesar/r1/alive/*"
    assert T.parse_traj_key("minesar/r1/traj/ugv/host-2.7", "r1") == ("ugv", "host-2.7")
    assert T.parse_actor_key(T.alive_key("r1", "x9"), kind="alive") == "x9"
    assert T.parse_actor_key(T.stats_key("r1", "x9")) == "x9"
    assert T.parse_key(T.weights_key("r1")) == T.ParsedKey("r1", "weights")
    assert T.parse_key(T.traj_key("r1", "uav", "a")) == T.ParsedKey("r1", "traj", "uav", "a")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a*", "$x", "a$b", "#", "a?b", "@admin", " a", "a b",
                                 "-lead", ".", "x" * 65, "é", "a\nb", None, 3])
def test_invalid_ids_rejected(bad):
    assert not T.is_valid_id(bad)
    with pytest.raises(WireError) as ei:
        T.traj_key("run", "uav", bad)
    assert ei.value.reason == "actor_id"
    with pytest.raises(WireError) as ei:
        T.weights_key(bad)
    assert ei.value.reason == "run_id"


@pytest.mark.parametrize("key,reason", [
    ("other/r1/weights", "key"),
    ("minesar/r1", "key"),
    ("minesar/r1/weights/x", "key"),
    ("minesar/r1/traj/uav", "key"),
    ("minesar/r1/traj/tank/a", "unknown_agent"),
    ("minesar/r1/traj/uav/a*", "actor_id"),
    ("minesar/r$/stats/a", "run_id"),
    ("minesar/r2/alive/a", "run_id"),     # parsed for run r1
    ("minesar/r1/nope/a", "key"),
])
def test_bad_keys(key, reason):
    with pytest.raises(WireError) as ei:
        T.parse_key(key, run_id="r1")
    assert ei.value.reason == reason


def test_wrong_kind():
    with pytest.raises(WireError):
        T.parse_traj_key(T.stats_key("r", "a"))
    with pytest.raises(WireError):
        T.parse_actor_key(T.weights_key("r"))
    with pytest.raises(WireError):
        T.parse_actor_key(T.stats_key("r", "a"), kind="alive")
    with pytest.raises(WireError) as ei:
        T.traj_key("r", "tank", "a")
    assert ei.value.reason == "unknown_agent"
