"""The SITL's lockstep clock before an episode starts: a client that streams holds it, even when
it lags a few ticks behind; one that stopped streaming does not (deploy.sitl._await_setpoints)."""
from __future__ import annotations

import time

import pytest

from deploy.link import free_udp_ports
from deploy.sitl import MineSITL


@pytest.fixture
def sitl():
    pu, pg = free_udp_ports(2)
    s = MineSITL("original", 0, f"udpout:127.0.0.1:{pu}", f"udpout:127.0.0.1:{pg}", speed=0, lockstep=True,
                 quiet=True)
    s._reset()
    s.tick = 40
    yield s
    for v in s.vehicles.values():
        v.link.close()


def lag(s: MineSITL, ticks: int) -> None:
    """The UAV's client answered the telemetry ``ticks`` ticks ago and nothing since."""
    v = s.vehicles["uav"]
    v.setpoint_tag_ms = s.now_ms - int(round(ticks * s.dt_ms))
    v.setpoint_ms = float(v.setpoint_tag_ms)


def test_a_client_a_few_ticks_behind_holds_the_clock(sitl) -> None:
    # the world runs ahead at 10x real time until the first setpoint lands, so a busy client's
    # answers arrive ticks late: the clock must wait for it, or its stream goes stale and PX4-style
    # OFFBOARD is refused (a flaky TEMPORARILY_REJECTED in test_flight_matches_the_simulator)
    lag(sitl, 3)
    t0 = time.monotonic()
    sitl._await_setpoints()
    assert time.monotonic() - t0 >= 0.9 and sitl.lockstep_timeouts == 1


def test_a_client_that_stopped_streaming_does_not_hold_it(sitl) -> None:
    lag(sitl, 6)   # 0.6 s of sim time: past COM_OF_LOSS_T (0.5 s)
    assert sitl.vehicles["uav"].loss_timeout_ms == 500
    t0 = time.monotonic()
    sitl._await_setpoints()
    assert time.monotonic() - t0 < 0.5 and sitl.lockstep_timeouts == 0


def test_no_setpoint_yet_does_not_hold_it(sitl) -> None:
    t0 = time.monotonic()
    sitl._await_setpoints()
    assert time.monotonic() - t0 < 0.5 and sitl.lockstep_timeouts == 0
