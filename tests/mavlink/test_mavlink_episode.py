"""minesar.mavlink.episode: every event survives the wire (encode -> bytes -> decode), foreign
NAMED_VALUE_INTs are not ours, malformed ones of ours are refused, and the announcer sends the
structured message before its human text."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from minesar.mavlink import FrameReader, FrameWriter
from minesar.mavlink.episode import (EPISODE_NAMES, AgentDone, AgentOutcome, EpisodeAnnouncer, EpisodeEnd,
                                     EpisodeMessageError, EpisodeReady, EpisodeStart, decode_episode, encode_episode)
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID


def wire(msg) -> M.MAVLink_message:
    """Through real MAVLink 2 bytes and back."""
    frames = FrameReader().read(FrameWriter(UAV_SYSTEM_ID, AUTOPILOT_COMPONENT).pack(msg))
    assert len(frames) == 1
    return frames[0]


EVENTS = [EpisodeReady(0), EpisodeReady(12345), EpisodeStart(7), EpisodeEnd(3, True), EpisodeEnd(3, False),
          EpisodeEnd(2**31 - 1, True)] + [AgentDone(a, o) for a in ("uav", "ugv") for o in AgentOutcome]


@pytest.mark.parametrize("event", EVENTS, ids=repr)
def test_every_event_round_trips_through_the_wire(event) -> None:
    msg = encode_episode(event, 123_456)
    got = wire(msg)
    assert got.get_type() == "NAMED_VALUE_INT" and got.time_boot_ms == 123_456
    assert decode_episode(got) == event


def test_names_and_values_are_the_documented_table() -> None:
    """The table in docs/deploy.md: a third-party client implements exactly this."""
    cases = {EpisodeReady(4): ("ep_ready", 4), EpisodeStart(4): ("ep_start", 4), EpisodeEnd(4, True): ("ep_ok", 4),
             EpisodeEnd(4, False): ("ep_fail", 4), AgentDone("uav", AgentOutcome.ARRIVED): ("uav_done", 1),
             AgentDone("ugv", AgentOutcome.COLLIDED): ("ugv_done", 2),
             AgentDone("uav", AgentOutcome.TIMEOUT): ("uav_done", 3), AgentDone("ugv", AgentOutcome.CUT): ("ugv_done", 4)}
    for event, (name, value) in cases.items():
        m = wire(encode_episode(event, 0))
        assert (m.name, m.value) == (name, value), event
    assert set(EPISODE_NAMES) == {n for n, _ in cases.values()}
    assert all(len(n) <= 10 for n in EPISODE_NAMES)  # NAMED_VALUE_INT.name is char[10]
    assert [(o.name, o.value) for o in AgentOutcome] == [("ARRIVED", 1), ("COLLIDED", 2), ("TIMEOUT", 3), ("CUT", 4)]
    # docs/deploy.md lists every name and code
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[2] / "docs" / "deploy.md").read_text()
    for n in EPISODE_NAMES:
        assert f"`{n}`" in doc, n


def test_outcome_from_the_envs_flags() -> None:
    assert AgentOutcome.from_flags(True, False, False) is AgentOutcome.ARRIVED
    assert AgentOutcome.from_flags(False, True, False) is AgentOutcome.COLLIDED
    assert AgentOutcome.from_flags(False, False, True) is AgentOutcome.TIMEOUT
    assert AgentOutcome.from_flags(False, False, False) is AgentOutcome.CUT
    assert [o.tag for o in AgentOutcome] == ["arr", "col", "tmo", "cut"]


@pytest.mark.parametrize("msg", [
    M.MAVLink_named_value_int_message(0, b"rpm", 3000),              # an autopilot's own value
    M.MAVLink_named_value_int_message(0, b"ep_readyX", 1),           # near, but not a protocol name
    M.MAVLink_named_value_float_message(0, b"ep_ready", 1.0),        # another message type
    M.MAVLink_statustext_message(6, b"ep 3 end ok uav=arr ugv=arr t=10.7", 0, 0),  # the prose: never parsed
])
def test_messages_that_are_not_the_protocols_are_none(msg) -> None:
    assert decode_episode(wire(msg)) is None


@pytest.mark.parametrize("name, value, match", [
    (b"ep_ready", -1, "ep_ready: episode index -1 < 0"),
    (b"ep_start", -5, "ep_start: episode index -5 < 0"),
    (b"ep_ok", -2**31, "ep_ok: episode index"),
    (b"ep_fail", -1, "ep_fail: episode index -1"),
    (b"uav_done", 0, "uav_done: 0 is not an outcome code"),
    (b"ugv_done", 5, "ugv_done: 5 is not an outcome code"),
    (b"uav_done", -1, "uav_done: -1 is not an outcome code"),
])
def test_malformed_protocol_messages_are_refused(name, value, match) -> None:
    with pytest.raises(EpisodeMessageError, match=match):
        decode_episode(wire(M.MAVLink_named_value_int_message(0, name, value)))


@pytest.mark.parametrize("event, t_ms, match", [
    (EpisodeReady(-1), 0, "episode index must be an int in 0..2147483647"),
    (EpisodeStart(2**31), 0, "episode index must be"),
    (EpisodeReady(True), 0, "episode index must be"),
    (EpisodeEnd(1, 1), 0, "success must be a bool"),
    (AgentDone("tank", AgentOutcome.ARRIVED), 0, "agent must be one of"),
    (AgentDone("uav", 9), 0, "9 is not a valid AgentOutcome"),
    (EpisodeReady(1), -1, "time_boot_ms must be an int >= 0"),
    ("ep 1 ready", 0, "not an episode event"),
])
def test_bad_events_are_not_sent(event, t_ms, match) -> None:
    with pytest.raises(ValueError, match=match):
        encode_episode(event, t_ms)


def test_announcer_sends_the_structured_message_then_the_text() -> None:
    sent: list = []
    a = EpisodeAnnouncer(sent.append)
    assert a.ready(2, "OFFBOARD", 100) == "ep 2 ready: arm, OFFBOARD to start"
    assert a.start(2, 200) == "ep 2 start"
    assert a.agent_done("uav", AgentOutcome.ARRIVED, 300) == "uav arrived at victim, holding"
    assert a.agent_done("ugv", AgentOutcome.COLLIDED, 310) == "ugv collided"
    assert a.agent_done("ugv", AgentOutcome.CUT, 320) == "ugv episode over (cut), holding"
    text = a.end(2, False, {"uav": AgentOutcome.ARRIVED, "ugv": AgentOutcome.TIMEOUT}, 12.34, 400)
    assert text == "ep 2 end fail uav=arr ugv=tmo t=12.3"
    assert a.end(3, True, {"uav": AgentOutcome.ARRIVED}, 8.9, 500) == "ep 3 end ok uav=arr ugv=- t=8.9"
    msgs = [wire(m) for m in sent]
    assert [m.get_type() for m in msgs] == ["NAMED_VALUE_INT", "STATUSTEXT"] * 7
    events = [decode_episode(m) for m in msgs[::2]]
    assert events == [EpisodeReady(2), EpisodeStart(2), AgentDone("uav", AgentOutcome.ARRIVED),
                      AgentDone("ugv", AgentOutcome.COLLIDED), AgentDone("ugv", AgentOutcome.CUT),
                      EpisodeEnd(2, False), EpisodeEnd(3, True)]
    assert [m.time_boot_ms for m in msgs[::2]] == [100, 200, 300, 310, 320, 400, 500]
    assert msgs[7].severity == M.MAV_SEVERITY_CRITICAL and msgs[1].severity == M.MAV_SEVERITY_INFO
    assert msgs[11].text == "ep 2 end fail uav=arr ugv=tmo t=12.3"
