"""The mine world as two MAVLink vehicles, the way PX4 SITL presents itself on its offboard link.

    python -m deploy.sitl --layout original --seed 0 \
        --uav udpout:127.0.0.1:14540 --ugv udpout:127.0.0.1:14541 \
        [--randomize-obstacles | --randomize-layout | --randomize-mine] [--randomize-vehicle] \
        [--speed X] [--lockstep] [--signing-key FILE] [--episodes N] [--stage 1|2] [--json OUT]

The world is an ``EnvConfig`` (``minesar.sim.env_config``), given by the same env flags as the
learner's (``add_env_arguments``), so a policy flies in the env it trained or is evaluated in.

UAV: system 1 (``minesar.mavlink.ids``), MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, PX4 custom modes (HOLD, OFFBOARD),
commanded by SET_ATTITUDE_TARGET (body rates + thrust, type_mask 128). UGV: system 2,
MAV_TYPE_GROUND_ROVER, commanded by SET_POSITION_TARGET_LOCAL_NED (body velocity + yaw rate).
Both run in one ``MineEnv`` (the training world, same sensors, same episode rules), driven through
its public API: ``sensors(agent)`` (readings in metres and radians) for the telemetry and
``step_commands`` for what the autopilots execute.

Streams, in simulated time: every control tick (the layout's control_hz, 10 Hz):
ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, OBSTACLE_DISTANCE,
the UAV's DISTANCE_SENSOR per down beam and a LANDING_TARGET per down beam that sees the
victim; at 1 Hz: HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION. The local origin
(x north along the tunnel, y east, z down) is placed at PX4 SITL's default home.

Episodes: episode k (seed SEED + k, as ``minesar.eval --seed SEED``) waits, frozen, with both
vehicles disarmed in HOLD ("ep k ready") until every acting vehicle is armed and in OFFBOARD,
then runs ("ep k start") until the env's rules end it ("ep k end ok|fail ..."); then the next
is reset. Announcements follow ``minesar.mavlink.episode``: a NAMED_VALUE_INT per event from the
UAV (what clients parse), each with a STATUSTEXT for people. ``--speed X`` runs X times faster than
real time (0 = as fast as possible, only sensible with ``--lockstep``); ``--lockstep`` waits each
tick (at most 1 s) for the setpoint answering the last telemetry tick, as PX4 SITL's lockstep
waits for its simulator, so a bridge's timing cannot change an episode.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from deploy import px4
from deploy.cli import stop_on_signals
from deploy.link import UdpLink, read_signing_key
from deploy.vehicle import Vehicle
from minesar.mavlink import DownBeams, ObstacleSectors, TelemetryEncoder, beam_quaternion
from minesar.mavlink.episode import AgentOutcome, EpisodeAnnouncer
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID, UGV_SYSTEM_ID
from minesar.mavlink.telemetry import Attitude, AttitudeQuaternion, LocalPositionNED
from minesar.sim import HOLD
from minesar.sim.env_config import EnvConfig, add_env_arguments, env_from_arguments
from minesar.sim.spec import UAV_DOWN_BEAM_ANGLES_DEG, UAV_FORWARD_BEAM_ANGLES_DEG, UGV_BEAM_ANGLES_DEG, stage_agents
from minesar.stats import wilson_interval

M = mavlink2
HOME_LAT, HOME_LON, HOME_ALT_M = 47.397742, 8.545594, 488.0  # PX4 SITL's default home
_EARTH_R = 6378137.0


def _latlon(x: float, y: float) -> tuple[int, int]:
    lat = HOME_LAT + math.degrees(x / _EARTH_R)
    lon = HOME_LON + math.degrees(y / (_EARTH_R * math.cos(math.radians(HOME_LAT))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def agent_outcome(env: Any, agent: str) -> AgentOutcome:
    """How ``agent``'s part of the env's episode ended (its ``outcome`` flags)."""
    oc = env.outcome[agent]
    return AgentOutcome.from_flags(oc["arrived"], oc["collided"], oc["timeout"])


def episode_result(env: Any, episode: int, seed: int) -> dict[str, Any]:
    """A finished episode's record (the SITLs' ``results`` rows)."""
    oc = env.outcome
    return {"episode": episode, "seed": seed, "success": bool(env.task_success),
            "uav_arrived": oc["uav"]["arrived"], "collided": oc["uav"]["collided"] or oc["ugv"]["collided"],
            "timeout": oc["uav"]["timeout"] or oc["ugv"]["timeout"], "time_s": env.t * env.dt}


def announce_end(announcer: EpisodeAnnouncer, env: Any, res: dict[str, Any], t_ms: int) -> str:
    """Announce the end of ``res``'s episode with the acting agents' outcomes; the text back."""
    acting = ("uav",) if env.stage == 1 else ("uav", "ugv")
    return announcer.end(res["episode"], res["success"], {a: agent_outcome(env, a) for a in acting}, res["time_s"],
                         t_ms)


class VehicleTelemetry:
    """Packs one vehicle's tick of telemetry from the env's own sensor readings."""

    def __init__(self, agent: str, system_id: int, env: Any, signing_key: bytes | None) -> None:
        L = env.layout
        self.agent = agent
        if agent == "uav":
            sectors = ObstacleSectors(UAV_FORWARD_BEAM_ANGLES_DEG, max_distance_m=L.uav_forward_range)
            self.down = DownBeams(UAV_DOWN_BEAM_ANGLES_DEG, L.down_beam_tilt_deg)
            self.down_q = [beam_quaternion(a, L.down_beam_tilt_deg) for a in UAV_DOWN_BEAM_ANGLES_DEG]
        else:
            sectors = ObstacleSectors(UGV_BEAM_ANGLES_DEG, max_distance_m=L.ugv_lidar_range)
        self.enc = TelemetryEncoder(system_id, AUTOPILOT_COMPONENT, sectors, signing_key)

    def frames(self, env: Any, t_ms: int) -> list[bytes]:
        """Sensors first, LOCAL_POSITION_NED last: a receiver acts when the position arrives."""
        e = self.enc
        r = env.sensors(self.agent)
        out: list[bytes] = []
        if self.agent == "uav":
            out.append(e.obstacle_distance(r.forward_ranges_m, t_ms * 1000))
            for k, d in enumerate(r.down_ranges_m):
                out.append(e.distance_sensor(k, d, r.down_max_range_m, self.down_q[k], t_ms))
            for tgt in self.down.targets(r.down_ranges_m, r.down_victim, t_ms * 1000):
                out.append(e.landing_target(tgt))
            w, x, y, z = r.quaternion
            p, q, rr = r.body_rates_rad_s
            out.append(e.attitude(Attitude(r.roll_rad, r.pitch_rad, r.yaw_rad, p, q, rr, t_ms)))
            out.append(e.attitude_quaternion(AttitudeQuaternion(w, x, y, z, p, q, rr, t_ms)))
        else:
            out.append(e.obstacle_distance(r.ranges_m, t_ms * 1000))
            out.append(e.attitude(Attitude(0.0, 0.0, r.yaw_rad, 0.0, 0.0, 0.0, t_ms)))
            c, s = math.cos(r.yaw_rad / 2), math.sin(r.yaw_rad / 2)
            out.append(e.attitude_quaternion(AttitudeQuaternion(c, 0.0, 0.0, s, 0.0, 0.0, 0.0, t_ms)))
        (px, py, pz), (vx, vy, vz), yaw = r.position_m, r.velocity_m_s, r.yaw_rad
        lat, lon = _latlon(px, py)
        hdg = int(round(math.degrees(yaw) % 360 * 100)) % 36000
        out.append(e.pack(M.MAVLink_global_position_int_message(
            t_ms, lat, lon, int((HOME_ALT_M - pz) * 1000), int(-pz * 1000), int(vx * 100), int(vy * 100),
            int(vz * 100), hdg)))
        out.append(e.local_position_ned(LocalPositionNED(px, py, pz, vx, vy, vz, t_ms)))
        return out


class MineSITL:
    """The world loop: receive, failsafe, step (when an episode runs), stream, sleep."""

    def __init__(self, env: EnvConfig | str, seed: int, uav: str, ugv: str, speed: float = 1.0,
                 lockstep: bool = False, signing_key: bytes | None = None, episodes: int | None = None,
                 stage: int = 2, quiet: bool = False) -> None:
        """``env``: the world's `EnvConfig` (a layout name means that layout, fixed)."""
        if speed < 0 or not math.isfinite(speed):
            raise ValueError(f"--speed must be >= 0, got {speed}")
        if speed == 0 and not lockstep:
            raise ValueError("--speed 0 (as fast as possible) needs --lockstep")
        if episodes is not None and episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {episodes}")
        self.env_config = env if isinstance(env, EnvConfig) else EnvConfig(layout=env).validate()
        self.env = self.env_config.make_env(stage=stage)
        self.stage, self.seed, self.speed, self.lockstep = stage, seed, speed, lockstep
        self.episodes, self.quiet = episodes, quiet
        self.dt_ms = 1000.0 / self.env.layout.control_hz
        self.vehicles = {
            "uav": Vehicle("uav", UdpLink(uav), UAV_SYSTEM_ID, M.MAV_TYPE_QUADROTOR, signing_key),
            "ugv": Vehicle("ugv", UdpLink(ugv), UGV_SYSTEM_ID, M.MAV_TYPE_GROUND_ROVER, signing_key,
                           max_speed=3.0 * self.env.ugv_params.speed_scale, max_yaw_rate=self.env.ugv_params.turn_rate),
        }
        self.telemetry = {a: VehicleTelemetry(a, v.system_id, self.env, signing_key) for a, v in self.vehicles.items()}
        for v in self.vehicles.values():
            v.statustext = self._say
            v.on_request = self._request_handler(v)
        self.announcer = EpisodeAnnouncer(self.vehicles["uav"].send)  # from the UAV's system id
        self.acting = stage_agents(stage)
        self.tick = 0
        self.episode = -1
        self.state = "waiting"
        self.results: list[dict[str, Any]] = []
        self.stop = False
        self.lockstep_timeouts = 0

    # ------------------------------------------------------------------ helpers
    @property
    def now_ms(self) -> int:
        return int(round(self.tick * self.dt_ms))

    def _say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """A vehicle's own STATUSTEXT (armed, failsafe, ...), sent from the UAV and printed."""
        self.vehicles["uav"].status(text, severity)
        self._print(text)

    def _print(self, text: str) -> None:
        if not self.quiet:
            print(f"[sitl {self.now_ms / 1000:8.1f}s] {text}", flush=True)

    def _request_handler(self, v: Vehicle):
        def handle(msg_id: int) -> int:
            if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)  # deploy.params sends C-cast values
                v.send(M.MAVLink_autopilot_version_message(caps, (1 << 24) | (15 << 16), 0, 0, 0, bytes(8), bytes(8),
                                                           bytes(8), 0, 0, v.system_id, bytes(18)))
                return px4.ACCEPTED
            if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
                self._home(v)
                return px4.ACCEPTED
            return px4.DENIED
        return handle

    def _home(self, v: Vehicle) -> None:
        lat, lon = _latlon(0.0, 0.0)
        v.send(M.MAVLink_home_position_message(lat, lon, int(HOME_ALT_M * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                               0.0, 0.0, 0.0, self.now_ms * 1000))

    # ------------------------------------------------------------------ episodes
    def _reset(self) -> None:
        self.episode += 1
        self.env.reset(seed=self.seed + self.episode)
        for v in self.vehicles.values():
            v.reset()
        self.state = "waiting"
        self._print(self.announcer.ready(self.episode, "OFFBOARD", self.now_ms))

    def _maybe_start(self) -> None:
        vs = [self.vehicles[a] for a in self.acting]
        if all(v.armed and v.offboard for v in vs):
            self.state = "running"
            self.vehicles["uav"].in_flight = True
            self._print(self.announcer.start(self.episode, self.now_ms))

    def _step(self) -> None:
        env = self.env
        actions: dict[str, Any] = {}
        for a in env.agents:
            cmd = self.vehicles[a].command()
            actions[a] = HOLD if cmd is None else cmd
        active = list(env.agents)
        _, _, term, trunc, _ = env.step_commands(actions)
        for a in active:
            if not (term.get(a) or trunc.get(a)):
                continue
            v, outcome = self.vehicles[a], agent_outcome(env, a)
            if outcome is AgentOutcome.COLLIDED:
                v.crashed, v.armed, v.in_flight = True, False, False
            v.set_mode(px4.MODE_HOLD)
            self._print(self.announcer.agent_done(a, outcome, self.now_ms))
        if not env.agents:
            self._end()

    def _end(self) -> None:
        res = {**episode_result(self.env, self.episode, self.seed + self.episode),
               "victim_branch": self.env.victim_branch}
        self.results.append(res)
        self._print(announce_end(self.announcer, self.env, res, self.now_ms))
        self.state = "ended"
        self.end_tick = self.tick

    # ------------------------------------------------------------------ loop
    def _receive(self) -> None:
        for v in self.vehicles.values():
            v.receive(self.now_ms)

    def _await_setpoints(self) -> None:
        """Lockstep: each vehicle that streams setpoints must answer the last telemetry tick.

        While an episode runs that is every acting vehicle in OFFBOARD; before it starts, every
        vehicle streaming this episode whose last setpoint answered a tick within the setpoint-loss
        timeout. So a frozen world waiting for arming cannot run its clock past that timeout while a
        client is busy, even one that lags a few ticks behind (the world runs ahead at 10x real time
        until the first setpoint lands); a client that stopped streaming no longer holds it."""
        last_sent = self.now_ms  # the telemetry streamed at the end of the previous loop
        if self.state == "running":
            waiting = [v for a, v in self.vehicles.items() if a in self.env.agents and v.offboard and v.armed]
        else:
            waiting = [v for v in self.vehicles.values()
                       if v.setpoint_tag_ms >= 0 and last_sent - v.setpoint_tag_ms < v.loss_timeout_ms]
        deadline = time.monotonic() + 1.0
        while any(v.setpoint_tag_ms < last_sent for v in waiting):
            if time.monotonic() > deadline:
                self.lockstep_timeouts += 1
                if not self.quiet:
                    late = ", ".join(v.name for v in waiting if v.setpoint_tag_ms < last_sent)
                    print(f"[sitl {self.now_ms / 1000:8.1f}s] lockstep: no setpoint from {late} within 1 s", flush=True)
                return
            time.sleep(0.0002)
            self._receive()
            if self.state == "running":
                waiting = [v for v in waiting if v.offboard]

    def _stream(self) -> None:
        t = self.now_ms
        hz1 = self.tick % max(1, int(round(1000.0 / self.dt_ms))) == 0
        for a, v in self.vehicles.items():
            if hz1:
                v.heartbeat()
                v.sys_status()
                v.extended_sys_state()
                self._home(v)
            for frame in self.telemetry[a].frames(self.env, t):
                v.send_frame(frame)

    def run(self) -> dict[str, Any]:
        self._reset()
        period = self.dt_ms / 1000.0 / self.speed if self.speed > 0 else 0.0
        # between episodes (frozen world) time runs at least at 10x real time: a lockstep world
        # at unlimited speed would otherwise burn through the setpoint-loss timeout unseen
        idle_period = max(period, self.dt_ms / 1000.0 / 10.0)
        next_t = time.monotonic()
        while not self.stop:
            self._receive()
            for v in self.vehicles.values():
                v.check_failsafe(self.now_ms)
            if self.state == "waiting":
                if self.lockstep:
                    self._await_setpoints()
                self._maybe_start()
            if self.state == "running":
                if self.lockstep:
                    self._await_setpoints()
                self._step()
            elif self.state == "ended" and self.tick - self.end_tick >= 10:  # a second between episodes
                if self.episodes is not None and len(self.results) >= self.episodes:
                    break
                self._reset()
            self.tick += 1
            self._stream()
            step_period = period if self.state == "running" else idle_period
            if step_period:
                next_t += step_period
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -1.0:  # fell far behind (suspended): do not race to catch up
                    next_t = time.monotonic()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        n = len(self.results)
        k = sum(r["success"] for r in self.results)
        lo, hi = wilson_interval(k, n)
        layout = self.env.layout.name if self.env_config.randomize == "none" else self.env_config.layout
        return {"layout": layout, "env": self.env_config.to_dict(), "stage": self.stage, "seed": self.seed, "episodes": n,
                "success_rate": k / n if n else None, "ci95": [lo, hi],
                "uav_arrival_rate": sum(r["uav_arrived"] for r in self.results) / n if n else None,
                "refused": {a: dict(v.refused) for a, v in self.vehicles.items()},
                "accepted_setpoints": {a: v.accepted_setpoints for a, v in self.vehicles.items()},
                "lockstep_timeouts": self.lockstep_timeouts, "results": self.results}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_env_arguments(ap, layout_help="builtin layout or YAML file (default: original)")
    ap.add_argument("--seed", type=int, default=0, help="episode k uses seed SEED+k (default: %(default)s)")
    ap.add_argument("--uav", default="udpout:127.0.0.1:14540", help="UAV link (default: %(default)s)")
    ap.add_argument("--ugv", default="udpout:127.0.0.1:14541", help="UGV link (default: %(default)s)")
    ap.add_argument("--speed", type=float, default=1.0, help="x real time; 0 = unlimited with --lockstep")
    ap.add_argument("--lockstep", action="store_true", help="wait each tick for the setpoint answering it")
    ap.add_argument("--signing-key", default=None, help="MAVLink 2 signing key file (hex, raw 32 bytes or passphrase)")
    ap.add_argument("--episodes", type=int, default=None, help="run N episodes, then exit (default: forever)")
    ap.add_argument("--stage", type=int, choices=(1, 2), default=2,
                    help="2: both vehicles act; 1: only the UAV (the UGV stands still)")
    ap.add_argument("--json", default=None, help="write the summary (success, CI, refusals) here at exit")
    ap.add_argument("--quiet", action="store_true", help="no announcements on stdout")
    args = ap.parse_args(argv)
    try:
        env = env_from_arguments(args)
        key = read_signing_key(args.signing_key) if args.signing_key else None
        sitl = MineSITL(env, args.seed, args.uav, args.ugv, args.speed, args.lockstep, key, args.episodes,
                        args.stage, args.quiet)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    stop_on_signals(sitl)
    print(f"sitl: {env.describe()}, UAV sys {UAV_SYSTEM_ID} -> {args.uav}, UGV sys {UGV_SYSTEM_ID} -> {args.ugv}, "
          f"{'lockstep ' if args.lockstep else ''}speed {args.speed:g}x", flush=True)
    summary = sitl.run()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2)
    if summary["episodes"]:
        lo, hi = summary["ci95"]
        print(f"sitl: {summary['episodes']} episodes, success {summary['success_rate']:.1%} "
              f"(95% CI {lo:.1%} .. {hi:.1%}), refused {summary['refused']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
