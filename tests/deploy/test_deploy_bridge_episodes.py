"""The bridge follows episodes from the structured protocol only (minesar.mavlink.episode):
NAMED_VALUE_INTs drive it, STATUSTEXT prose never does, malformed ones are dropped and counted."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

pytest.importorskip("onnxruntime")

from deploy import px4  # noqa: E402
from deploy.bridge import FlightBridge  # noqa: E402
from deploy.link import free_udp_ports  # noqa: E402
from minesar.mavlink import FrameReader, FrameWriter  # noqa: E402
from minesar.mavlink.episode import (AgentDone, AgentOutcome, EpisodeEnd, EpisodeReady, EpisodeStart,  # noqa: E402
                                     encode_episode)
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID, UGV_SYSTEM_ID  # noqa: E402


@pytest.fixture
def bridge(exported_policy):
    pu, pg = free_udp_ports(2)
    b = FlightBridge(exported_policy, f"udpin:127.0.0.1:{pu}", f"udpin:127.0.0.1:{pg}", connect_timeout_s=5,
                     log=lambda s: None)
    for name, sysid in (("uav", UAV_SYSTEM_ID), ("ugv", UGV_SYSTEM_ID)):
        feed(b, name, M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, px4.BASE_CUSTOM,
                                                  px4.MODE_HOLD, M.MAV_STATE_STANDBY, 3), sysid)
        b.sides[name].sending = True  # as run() starts: a vehicle that never announces is one sortie
    yield b
    b.close()


def feed(b: FlightBridge, side: str, msg, sysid: int = UAV_SYSTEM_ID) -> None:
    """``msg`` as the bridge receives it: MAVLink 2 bytes from ``sysid``, through the side's reader."""
    (m,) = FrameReader().read(FrameWriter(sysid, AUTOPILOT_COMPONENT).pack(msg))
    b._on_frame(b.sides[side], m, 0.0)


def text(s: str):
    return M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, s.encode(), 0, 0)


def test_statustext_prose_never_drives_episodes(bridge) -> None:
    for s in ("ep 0 ready: arm, OFFBOARD to start", "ep 0 start", "uav arrived at victim, holding", "ugv collided",
              "ep 0 end ok uav=arr ugv=arr t=10.7"):
        feed(bridge, "uav", text(s))
    assert not bridge.announced and bridge.episode is None and bridge.results == []
    assert all(s.sending for s in bridge.sides.values())  # a sortie: nothing stopped it
    assert all(s.requested_mode is None for s in bridge.sides.values())


def test_a_whole_episode_from_named_value_ints(bridge) -> None:
    feed(bridge, "uav", encode_episode(EpisodeReady(0), 0))
    assert bridge.announced and bridge.episode == 0 and not bridge.running
    assert all(s.sending for s in bridge.sides.values())
    feed(bridge, "uav", encode_episode(EpisodeReady(0), 2000))  # a repeat: nothing new
    assert bridge.episode == 0
    feed(bridge, "uav", encode_episode(EpisodeStart(0), 3000))
    assert bridge.running
    feed(bridge, "uav", encode_episode(AgentDone("uav", AgentOutcome.ARRIVED), 9000))
    uav, ugv = bridge.sides["uav"], bridge.sides["ugv"]
    assert not uav.sending and uav.requested_mode == uav.profile.hold_mode  # an arrived UAV is held
    assert ugv.sending and ugv.requested_mode is None
    feed(bridge, "uav", encode_episode(AgentDone("ugv", AgentOutcome.COLLIDED), 9500))
    assert not ugv.sending and ugv.requested_mode is None  # a crashed rover is not asked to HOLD
    feed(bridge, "uav", encode_episode(EpisodeEnd(0, False), 9600))
    assert not bridge.running
    assert bridge.results == [{"episode": 0, "success": False, "outcomes": {"uav": "arrived", "ugv": "collided"}}]
    feed(bridge, "uav", encode_episode(EpisodeEnd(0, True), 9700))  # the same episode again: kept once
    assert len(bridge.results) == 1
    feed(bridge, "uav", encode_episode(EpisodeReady(1), 10_000))
    assert bridge.episode == 1 and bridge.episode_outcomes == {} and all(s.sending for s in bridge.sides.values())
    feed(bridge, "uav", encode_episode(EpisodeStart(1), 11_000))
    feed(bridge, "uav", encode_episode(EpisodeEnd(1, True), 20_000))
    assert bridge.results[1] == {"episode": 1, "success": True, "outcomes": {}}
    assert bridge.summary()["successes"] == 1


@pytest.mark.parametrize("name, value", [(b"ep_ready", -1), (b"ep_ok", -3), (b"uav_done", 9), (b"ugv_done", 0)])
def test_malformed_episode_messages_are_dropped_and_counted(bridge, name, value) -> None:
    feed(bridge, "uav", M.MAVLink_named_value_int_message(0, name, value))
    assert not bridge.announced and bridge.results == [] and all(s.sending for s in bridge.sides.values())
    assert bridge.summary()["refused"]["uav"] == {"bad_episode_message": 1}


def test_other_named_values_and_other_systems_are_ignored(bridge) -> None:
    feed(bridge, "uav", M.MAVLink_named_value_int_message(0, b"rpm", 3))
    feed(bridge, "uav", encode_episode(EpisodeReady(4), 0), sysid=7)  # not the UAV's system
    assert not bridge.announced and bridge.episode is None
    assert bridge.summary()["refused"]["uav"] == {}
