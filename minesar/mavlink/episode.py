"""The episode protocol: how a simulated world tells a flight client where an episode stands.

A world (``deploy.sitl``, ``deploy.mine_json``) runs episodes one after the other. It announces
each change as one MAVLink 2 NAMED_VALUE_INT (#252) from the UAV's system id: the ``name``
(at most 10 characters, NUL-padded on the wire) says what happened, the int32 ``value`` carries
the episode index or an outcome code, ``time_boot_ms`` is the world's clock. One message is one
fact, so a client never needs two messages to understand one. Beside each, for people (ground
stations, MAVProxy's console), a STATUSTEXT says the same in prose; a client must parse only the
NAMED_VALUE_INTs (``deploy.bridge`` does), never the prose.

=========  =====================  ===========================================================
name       value                  meaning
=========  =====================  ===========================================================
ep_ready   episode index k >= 0   episode k is reset, frozen: arm and switch to the flying mode
ep_start   episode index k        every acting vehicle is armed and flying: the world runs
uav_done   `AgentOutcome` code    the UAV's part of the running episode ended (arrived: it holds)
ugv_done   `AgentOutcome` code    the UGV's part of the running episode ended
ep_ok      episode index k        episode k ended, the task succeeded
ep_fail    episode index k        episode k ended, the task failed
=========  =====================  ===========================================================

A world may repeat ``ep_ready`` while it waits (a datagram can be lost); a client treats a
repeat of the episode it already knows as nothing new. Names that are not in the table are not
this protocol's (an autopilot's own NAMED_VALUE_INTs) and are ignored; one of these names with
a value outside its range is malformed (`EpisodeMessageError`). The table is documented for
third-party clients in docs/deploy.md ("Episode protocol").
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Callable, Union

from ._link import mavlink2

__all__ = [
    "AgentOutcome",
    "EpisodeReady",
    "EpisodeStart",
    "AgentDone",
    "EpisodeEnd",
    "EpisodeEvent",
    "EpisodeMessageError",
    "EPISODE_NAMES",
    "encode_episode",
    "decode_episode",
    "EpisodeAnnouncer",
]

M = mavlink2
_NamedValueInt = M.MAVLink_named_value_int_message
_INT32_MAX = 2**31 - 1
AGENTS = ("uav", "ugv")


class AgentOutcome(IntEnum):
    """How one agent's part of an episode ended (the value of ``uav_done`` / ``ugv_done``)."""

    ARRIVED = 1   # within theta_1 of the victim (the UAV then holds over it)
    COLLIDED = 2  # hit a wall, rock, the floor or the roof (deploy.sitl disarms it; deploy.mine_json's stand catches it armed)
    TIMEOUT = 3   # the episode's time limit passed
    CUT = 4       # ended by the other agent (the UGV when the UAV it follows collided)

    @classmethod
    def from_flags(cls, arrived: bool, collided: bool, timeout: bool) -> "AgentOutcome":
        """The outcome of the env's ``outcome[agent]`` flags (``minesar.sim.MineEnv.outcome``)."""
        if arrived:
            return cls.ARRIVED
        if collided:
            return cls.COLLIDED
        return cls.TIMEOUT if timeout else cls.CUT

    @property
    def tag(self) -> str:
        """Three letters for the human text (``uav=arr``)."""
        return {1: "arr", 2: "col", 3: "tmo", 4: "cut"}[int(self)]


@dataclass(frozen=True)
class EpisodeReady:
    index: int


@dataclass(frozen=True)
class EpisodeStart:
    index: int


@dataclass(frozen=True)
class AgentDone:
    agent: str            # "uav" or "ugv"
    outcome: AgentOutcome


@dataclass(frozen=True)
class EpisodeEnd:
    index: int
    success: bool


EpisodeEvent = Union[EpisodeReady, EpisodeStart, AgentDone, EpisodeEnd]
EPISODE_NAMES = ("ep_ready", "ep_start", "uav_done", "ugv_done", "ep_ok", "ep_fail")


class EpisodeMessageError(ValueError):
    """A NAMED_VALUE_INT with one of the protocol's names whose value is out of its range."""


def _check_index(index: int) -> int:
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index <= _INT32_MAX:
        raise ValueError(f"episode index must be an int in 0..{_INT32_MAX}, got {index!r}")
    return index


def encode_episode(event: EpisodeEvent, time_boot_ms: int) -> mavlink2.MAVLink_message:
    """The NAMED_VALUE_INT of ``event`` (pack it with a FrameWriter); ValueError for a bad event."""
    if isinstance(time_boot_ms, bool) or not isinstance(time_boot_ms, int) or time_boot_ms < 0:
        raise ValueError(f"time_boot_ms must be an int >= 0, got {time_boot_ms!r}")
    t = time_boot_ms & 0xFFFFFFFF
    if isinstance(event, EpisodeReady):
        name, value = "ep_ready", _check_index(event.index)
    elif isinstance(event, EpisodeStart):
        name, value = "ep_start", _check_index(event.index)
    elif isinstance(event, EpisodeEnd):
        if not isinstance(event.success, bool):
            raise ValueError(f"EpisodeEnd.success must be a bool, got {event.success!r}")
        name, value = ("ep_ok" if event.success else "ep_fail"), _check_index(event.index)
    elif isinstance(event, AgentDone):
        if event.agent not in AGENTS:
            raise ValueError(f"AgentDone.agent must be one of {AGENTS}, got {event.agent!r}")
        name, value = f"{event.agent}_done", int(AgentOutcome(event.outcome))
    else:
        raise ValueError(f"not an episode event: {event!r}")
    return _NamedValueInt(t, name.encode(), value)


def decode_episode(msg: mavlink2.MAVLink_message) -> EpisodeEvent | None:
    """The event a NAMED_VALUE_INT carries; None for any other message or a name that is not the
    protocol's. `EpisodeMessageError` for one of its names with a value out of range."""
    if type(msg) is not _NamedValueInt:
        return None
    name = msg.name
    if isinstance(name, (bytes, bytearray)):
        name = bytes(name).decode("ascii", errors="replace")
    name = name.rstrip("\x00")
    if name not in EPISODE_NAMES:
        return None
    value = msg.value
    if name.endswith("_done"):
        try:
            return AgentDone(name[:3], AgentOutcome(value))
        except ValueError:
            raise EpisodeMessageError(f"{name}: {value} is not an outcome code "
                                      f"({', '.join(f'{o.value} {o.name.lower()}' for o in AgentOutcome)})") from None
    if value < 0:
        raise EpisodeMessageError(f"{name}: episode index {value} < 0")
    if name == "ep_ready":
        return EpisodeReady(value)
    if name == "ep_start":
        return EpisodeStart(value)
    return EpisodeEnd(value, name == "ep_ok")


class EpisodeAnnouncer:
    """The world's side: each announcement sends the NAMED_VALUE_INT, then its STATUSTEXT, and
    returns the text (for the world's own log). ``send`` packs and sends one message from the
    UAV's system id (the vehicle's or the sensor computer's writer)."""

    def __init__(self, send: Callable[[mavlink2.MAVLink_message], None]) -> None:
        self.send = send

    def _say(self, event: EpisodeEvent, text: str, t_ms: int, severity: int = M.MAV_SEVERITY_INFO) -> str:
        self.send(encode_episode(event, t_ms))
        self.send(M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))
        return text

    def ready(self, index: int, fly_mode: str, t_ms: int) -> str:
        return self._say(EpisodeReady(index), f"ep {index} ready: arm, {fly_mode} to start", t_ms)

    def start(self, index: int, t_ms: int) -> str:
        return self._say(EpisodeStart(index), f"ep {index} start", t_ms)

    def agent_done(self, agent: str, outcome: AgentOutcome, t_ms: int) -> str:
        if outcome is AgentOutcome.ARRIVED:
            text, sev = f"{agent} arrived at victim, holding", M.MAV_SEVERITY_INFO
        elif outcome is AgentOutcome.COLLIDED:
            text, sev = f"{agent} collided", M.MAV_SEVERITY_CRITICAL
        else:
            text, sev = f"{agent} episode over ({outcome.name.lower()}), holding", M.MAV_SEVERITY_INFO
        return self._say(AgentDone(agent, outcome), text, t_ms, sev)

    def end(self, index: int, success: bool, outcomes: dict[str, AgentOutcome], time_s: float, t_ms: int) -> str:
        """``outcomes``: the acting agents' (stage 1: the UAV's only)."""
        tags = " ".join(f"{a}={outcomes[a].tag if a in outcomes else '-'}" for a in AGENTS)
        return self._say(EpisodeEnd(index, bool(success)),
                         f"ep {index} end {'ok' if success else 'fail'} {tags} t={time_s:.1f}", t_ms)
