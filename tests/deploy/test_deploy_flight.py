"""deploy.fly against deploy.sitl over UDP: episodes, parity with the simulator, signing, tlog,
and what happens when either side is killed."""
from __future__ import annotations

import os
import selectors
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from deploy import px4  # noqa: E402
from deploy.bridge import FlightBridge  # noqa: E402
from deploy.link import free_udp_ports  # noqa: E402
from deploy.sitl import MineSITL  # noqa: E402
from minesar.mavlink import FrameWriter  # noqa: E402
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(1, 33))


def fly(policy: Path, episodes: int, stage: int = 2, layout: str = "original", seed: int = 0, key: bytes | None = None,
        tlog: Path | None = None, during=None, setup=None) -> tuple[dict, dict, MineSITL]:
    """``setup(sitl, bridge)`` runs before either starts (the tick-by-tick test's recorders)."""
    pu, pg = free_udp_ports(2)
    sitl = MineSITL(layout, seed, f"udpout:127.0.0.1:{pu}", f"udpout:127.0.0.1:{pg}", speed=0, lockstep=True,
                    signing_key=key, episodes=episodes, stage=stage, quiet=True)
    bridge = FlightBridge(policy, f"udpin:127.0.0.1:{pu}", f"udpin:127.0.0.1:{pg}" if stage == 2 else None, key,
                          episodes=episodes, tlog=tlog, connect_timeout_s=10, log=lambda s: None)
    if setup:
        setup(sitl, bridge)
    out: dict = {}
    th = threading.Thread(target=lambda: out.update(sitl.run()), daemon=True)
    th.start()
    if during:
        threading.Thread(target=during, args=(sitl,), daemon=True).start()
    try:
        summary = bridge.run()
    finally:
        bridge.close()
        th.join(20)
        sitl.stop = True
    assert not th.is_alive(), "the SITL did not finish its episodes"
    return summary, out, sitl


def test_flight_matches_the_simulator(exported_policy) -> None:
    """Same seeds, same outcome as the in-process rollout of the torch policies."""
    from minesar.eval import load_agents, run_policy_episode
    from minesar.sim import make_env
    summary, sitl, _ = fly(exported_policy, episodes=4)
    assert summary["episodes"] == 4 and sitl["episodes"] == 4
    assert [r["success"] for r in summary["results"]] == [r["success"] for r in sitl["results"]]
    policies, _ = load_agents(ROOT / "models" / "mine-v1")
    env = make_env("original", stage=2)
    for r in sitl["results"]:
        sim = run_policy_episode(env, policies, seed=r["seed"])
        assert sim["success"] == r["success"]
        assert abs(env.t * env.dt - r["time_s"]) <= 1.0, (env.t * env.dt, r["time_s"])
    assert summary["success_rate"] >= 0.75
    assert summary["latency_telemetry_to_setpoint"]["uav"]["n"] > 100
    assert sitl["refused"] == {"uav": {}, "ugv": {}}
    assert sitl["lockstep_timeouts"] == 0


def test_flight_in_a_randomised_env_flies_the_envs_worlds(exported_policy) -> None:
    """The SITL builds its world from an EnvConfig (here the paper's protocol: obstacles, victim
    and starts redrawn per episode): episode k's world is the env's own for seed SEED + k, a new
    one every episode, and the bridge agrees with the SITL on every result. (Outcomes are not
    compared with an in-process rollout: mine-v1, trained on the fixed layout, is chaotic on
    redrawn obstacles, so the wire's centimetre rounding can change them.)"""
    from minesar.sim.env_config import EnvConfig
    env_cfg = EnvConfig(randomize="obstacles").validate()
    worlds: list = []

    def setup(sitl: MineSITL, bridge: FlightBridge) -> None:
        reset = sitl._reset

        def recording() -> None:
            reset()
            e = sitl.env
            worlds.append((tuple(e.world.obstacles), e.victim_branch, (e.uav.x, e.uav.y), (e.ugv.x, e.ugv.y)))
        sitl._reset = recording

    summary, sitl, _ = fly(exported_policy, episodes=3, layout=env_cfg, seed=10, setup=setup)
    assert sitl["env"] == env_cfg.to_dict() and sitl["layout"] == "original"
    assert [(r["episode"], r["success"]) for r in summary["results"]] == \
        [(r["episode"], r["success"]) for r in sitl["results"]]
    env = env_cfg.make_env(stage=2)
    for k, got in enumerate(worlds[:3]):
        env.reset(seed=10 + k)
        assert got == (tuple(env.world.obstacles), env.victim_branch, (env.uav.x, env.uav.y), (env.ugv.x, env.ugv.y))
        assert sitl["results"][k]["victim_branch"] == env.victim_branch
    assert len({w[0] for w in worlds[:3]}) == 3  # a new draw every episode
    fixed = EnvConfig().make_env(stage=2)
    fixed.reset(seed=10)
    assert tuple(fixed.world.obstacles) != worlds[0][0]  # not the fixed layout's obstacles


def test_bridge_observations_and_actions_equal_the_envs_tick_by_tick(exported_policy) -> None:
    """Every tick of a running episode: the observation the bridge builds from telemetry equals the
    env's own (ranges to the half centimetre the wire rounds to, the rest as float32 carries it).
    That includes the previous action: the env's is what it applied (decoded from the setpoint),
    the bridge's what it sent, so the two sides also agree on every action."""
    from minesar.sim.spec import UAV_OBS_SLICES, UGV_OBS_SLICES
    env_obs: dict[str, dict[int, np.ndarray]] = {"uav": {}, "ugv": {}}
    bridge_obs: dict[str, dict[int, np.ndarray]] = {"uav": {}, "ugv": {}}

    def setup(sitl: MineSITL, bridge: FlightBridge) -> None:
        for agent in ("uav", "ugv"):
            tel = sitl.telemetry[agent]

            def frames(env, t_ms, _agent=agent, _frames=tel.frames):
                if sitl.state == "running" and _agent in env.agents:
                    env_obs[_agent][t_ms] = np.array(env._observe(_agent))
                return _frames(env, t_ms)
            tel.frames = frames
        tick = {"uav": None, "ugv": None}
        for agent, send in (("uav", bridge._send_uav), ("ugv", bridge._send_ugv)):
            def wrapped(t, t_recv, _agent=agent, _send=send):
                tick[_agent] = t
                _send(t, t_recv)
            setattr(bridge, f"_send_{agent}", wrapped)
            pol = bridge.policies[agent]

            def act(obs, _agent=agent, _act=pol.act):
                if bridge.running:
                    bridge_obs[_agent][tick[_agent]] = np.array(obs)
                return _act(obs)
            pol.act = act

    _, sitl_out, sitl = fly(exported_policy, episodes=1, setup=setup)
    L = sitl.env.layout
    for agent, slices, ranges in (("uav", UAV_OBS_SLICES, {"forward_ranges": L.uav_forward_range,
                                                           "down_ranges": L.uav_down_range}),
                                  ("ugv", UGV_OBS_SLICES, {"ranges": L.ugv_lidar_range})):
        ticks = sorted(set(env_obs[agent]) & set(bridge_obs[agent]))
        assert len(ticks) >= 50 and len(ticks) >= 0.9 * len(env_obs[agent]), (agent, len(ticks), len(env_obs[agent]))
        for t in ticks:
            want, got = env_obs[agent][t], bridge_obs[agent][t]
            for name, s in slices.items():
                if name in ranges:
                    assert np.max(np.abs(got[s] - want[s])) <= 0.005 / ranges[name] + 1e-6, (agent, t, name)
                elif agent == "ugv" and name != "prev_action":
                    assert np.allclose(got[s], want[s], rtol=0, atol=2e-5), (agent, t, name, got[s], want[s])
                elif agent == "uav" and name == "prev_action":  # the env's: the setpoint decoded, to an ulp
                    assert np.allclose(got[s], want[s], rtol=0, atol=1e-6), (agent, t, name, got[s], want[s])
                else:
                    assert np.array_equal(got[s], want[s]), (agent, t, name, got[s], want[s])
    assert sitl_out["episodes"] == 1


def test_stage1_uav_only(exported_policy) -> None:
    summary, sitl, _ = fly(exported_policy, episodes=2, stage=1)
    assert summary["episodes"] == 2 and all(r["uav_arrived"] for r in sitl["results"])
    assert "ugv" not in summary["latency_telemetry_to_setpoint"]


def test_signed_flight_ignores_an_unsigned_attacker(exported_policy) -> None:
    def attack(sitl: MineSITL) -> None:
        from pymavlink.dialects.v20 import common as M
        w = FrameWriter(255, 190)  # unsigned
        port = sitl.vehicles["uav"].link.sock.getsockname()[1]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(200):
            for msg in (M.MAVLink_command_long_message(UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, px4.CMD_ARM_DISARM, 0, 0.0, 21196, 0, 0, 0, 0, 0),
                        M.MAVLink_set_attitude_target_message(0, UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, 128, [1, 0, 0, 0], 0, 0, 0, 0.0)):
                s.sendto(w.pack(msg), ("127.0.0.1", port))
            time.sleep(0.005)
    summary, sitl, _ = fly(exported_policy, episodes=2, key=KEY, during=attack)
    assert summary["episodes"] == 2 and summary["success_rate"] == 1.0
    assert sitl["refused"]["uav"].get("unsigned", 0) >= 100  # counted, never acted on


def test_tlog_reads_back_with_pymavlink(exported_policy, tmp_path) -> None:
    from pymavlink import mavutil
    tlog = tmp_path / "flight.tlog"
    fly(exported_policy, episodes=1, tlog=tlog)
    mlog = mavutil.mavlink_connection(str(tlog))
    seen: dict[str, int] = {}
    while (m := mlog.recv_match()) is not None:
        seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    for t in ("HEARTBEAT", "LOCAL_POSITION_NED", "OBSTACLE_DISTANCE", "DISTANCE_SENSOR", "SET_ATTITUDE_TARGET",
              "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_ACK", "STATUSTEXT", "NAMED_VALUE_INT"):
        assert seen.get(t, 0) > 0, (t, seen)


def test_failsafe_holds_the_uav_when_setpoints_stop(exported_policy) -> None:
    """Setpoints stop mid-flight: the UAV holds position and altitude, the UGV stops."""
    pu, pg = free_udp_ports(2)
    sitl = MineSITL("original", 0, f"udpout:127.0.0.1:{pu}", f"udpout:127.0.0.1:{pg}", speed=20, quiet=True,
                    episodes=1)
    bridge = FlightBridge(exported_policy, f"udpin:127.0.0.1:{pu}", f"udpin:127.0.0.1:{pg}", log=lambda s: None)
    th = threading.Thread(target=sitl.run, daemon=True)
    th.start()
    bt = threading.Thread(target=bridge.run, daemon=True)
    bt.start()
    deadline = time.monotonic() + 20
    while not (sitl.state == "running" and sitl.env.t > 20) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sitl.state == "running"
    bridge.stop = True  # the companion computer goes quiet
    bt.join(5)
    deadline = time.monotonic() + 10
    while sitl.vehicles["uav"].mode != px4.MODE_HOLD and time.monotonic() < deadline:
        time.sleep(0.01)
    uav, ugv = sitl.vehicles["uav"], sitl.vehicles["ugv"]
    assert uav.failsafe and uav.mode == px4.MODE_HOLD and ugv.mode == px4.MODE_HOLD
    u = sitl.env.uav
    before = (u.x, u.y, u.altitude, sitl.env.ugv.x, sitl.env.ugv.y)
    time.sleep(0.3)  # 60 more ticks at 20x
    after = (u.x, u.y, u.altitude, sitl.env.ugv.x, sitl.env.ugv.y)
    sitl.stop = True
    th.join(5)
    bridge.close()
    assert np.allclose(before, after, atol=1e-9), (before, after)


def _spawn(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


_UNREAD: dict[int, bytes] = {}  # pid -> output read past the line a _wait_line returned at


def _wait_line(p: subprocess.Popen, needle: str, timeout: float) -> list[str]:
    """The child's output lines up to the first that holds ``needle``; AssertionError after
    ``timeout`` seconds however silent the child is (select on the pipe, never a blocking
    readline), or as soon as it closes its output. Output past that line is kept for the next
    call; the text wrapper of ``p.stdout`` is never read, so ``communicate`` still works."""
    fd = p.stdout.fileno()
    buf = _UNREAD.pop(p.pid, b"")
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while True:
            lines = buf.split(b"\n")
            for i, line in enumerate(lines[:-1]):
                if needle.encode() in line:
                    _UNREAD[p.pid] = b"\n".join(lines[i + 1:])
                    return [x.decode(errors="replace") + "\n" for x in lines[:i + 1]]
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(left):
                why = f"not seen in {timeout} s"
                break
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                why = f"not seen before the child closed its output (exit {p.poll()})"
                break
            buf += chunk
    raise AssertionError(f"{needle!r} {why}: {buf.decode(errors='replace')[-2000:]}")


def test_wait_line_has_a_real_timeout() -> None:
    """A silent child fails the wait in its timeout, not pytest's 300 s; lines split across
    writes are found; what follows the line is there for the next wait."""
    code = ("import sys, time; sys.stdout.write('ab'); sys.stdout.flush(); time.sleep(0.3); "
            "print('c ready'); print('next'); sys.stdout.flush(); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert _wait_line(p, "ready", 10) == ["abc ready\n"]
        assert _wait_line(p, "next", 1) == ["next\n"]
        t = time.monotonic()
        with pytest.raises(AssertionError, match="'never' not seen in 1.0 s"):
            _wait_line(p, "never", 1.0)
        assert time.monotonic() - t < 3
    finally:
        p.kill()
        p.wait()
    done = subprocess.Popen([sys.executable, "-c", "print('bye')"], stdout=subprocess.PIPE, text=True)
    with pytest.raises(AssertionError, match=r"before the child closed its output \(exit"):
        _wait_line(done, "never", 30)
    done.wait()


def test_killing_the_bridge_leaves_a_holding_vehicle(exported_policy) -> None:
    pu, pg = free_udp_ports(2)
    sitl = _spawn(["deploy.sitl", "--uav", f"udpout:127.0.0.1:{pu}", "--ugv", f"udpout:127.0.0.1:{pg}", "--speed", "5"])
    fly_p = _spawn(["deploy.fly", "--policy", str(exported_policy), "--uav", f"udpin:127.0.0.1:{pu}",
                    "--ugv", f"udpin:127.0.0.1:{pg}"])
    try:
        _wait_line(sitl, "ep 0 start", 60)
        time.sleep(0.5)
        fly_p.kill()
        _wait_line(sitl, "Failsafe uav", 10)
        sitl.terminate()
        assert sitl.wait(10) == 0  # exits cleanly on SIGTERM, nothing hangs
    finally:
        for p in (sitl, fly_p):
            if p.poll() is None:
                p.kill()


def test_killing_the_vehicle_makes_the_bridge_exit_nonzero(exported_policy) -> None:
    pu, pg = free_udp_ports(2)
    sitl = _spawn(["deploy.sitl", "--uav", f"udpout:127.0.0.1:{pu}", "--ugv", f"udpout:127.0.0.1:{pg}", "--speed", "5"])
    fly_p = _spawn(["deploy.fly", "--policy", str(exported_policy), "--uav", f"udpin:127.0.0.1:{pu}",
                    "--ugv", f"udpin:127.0.0.1:{pg}", "--lost-s", "1.5"])
    try:
        _wait_line(fly_p, "mode OFFBOARD", 60)
        sitl.kill()
        t = time.monotonic()
        out, _ = fly_p.communicate(timeout=15)
        assert fly_p.returncode == 3, out
        assert "lost" in out and time.monotonic() - t < 10
    finally:
        for p in (sitl, fly_p):
            if p.poll() is None:
                p.kill()
