"""Stacked observations on the wire: the learner takes its own run's width and no other."""
from __future__ import annotations

import numpy as np
import pytest

from minesar.sim.spec import OBS_DIM
from minesar.wire import WireError, decode_segment, encode_segment
from minesar.wire import messages as M
from tests.wire.test_wire_messages import KW, make_segment


def widened(seg, frames):
    seg.obs, seg.next_obs = np.tile(seg.obs, frames), np.tile(seg.next_obs, frames)
    return seg


def test_a_segment_is_taken_at_the_runs_width_only():
    three = OBS_DIM["uav"] * 3
    data = encode_segment("r", "a-0", widened(make_segment("uav"), 3), obs_dim=three)
    _, seg = decode_segment(data, "r", obs_dims={"uav": three})
    assert seg.obs.shape[1] == three
    with pytest.raises(WireError, match=r"want \(T, 34\)") as e:   # a one-frame run's learner
        decode_segment(data, "r")
    assert e.value.reason == "shape"
    with pytest.raises(WireError, match=r"want \(T, 136\)"):       # a run of four frames
        decode_segment(data, "r", obs_dims={"uav": 4 * OBS_DIM["uav"]})
    with pytest.raises(WireError, match="shape"):                  # the sender's own check
        encode_segment("r", "a-0", widened(make_segment("uav"), 3))


def test_weights_declare_a_stacked_width_the_agent_may_have():
    assert M.check_net_kwargs("uav", dict(KW, obs_dim=3 * OBS_DIM["uav"]))["obs_dim"] == 102
    for bad in (9 * OBS_DIM["uav"], 2 * OBS_DIM["uav"] + 1):
        with pytest.raises(WireError, match="obs_dim") as e:
            M.check_net_kwargs("uav", dict(KW, obs_dim=bad))
        assert e.value.reason == "architecture"
