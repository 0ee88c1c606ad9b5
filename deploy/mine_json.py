"""The mine world as ArduPilot's JSON physics backend (libraries/SITL/SIM_JSON.cpp), in lockstep.

    python -m deploy.mine_json --layout original --seed 0 --episodes 50 \
        --autopilot udpin:127.0.0.1:14560 --sensors udpout:127.0.0.1:14570 [--stage 2 --ugv udpout:...]

ArduCopter SITL runs with ``--model JSON:127.0.0.1`` and ``--serial1 udpclient:127.0.0.1:14560``.
Per SITL frame it sends the motor PWMs (``<HHI16H>``: magic 18458, frame rate, frame count,
16 PWM in us) to UDP 9002; this process steps one MineEnv's UAV as a motor-level quadrotor
(``deploy.quad``) by 1/frame_rate and answers one compact JSON line (timestamp s, imu gyro and
accel_body, position and velocity NED, quaternion; no spaces after colons: SITL's parser is
strstr + sscanf). SITL waits for each answer, so physics and firmware run in lockstep; physics
slower than real time slows SITL down.

Every control tick (the layout's 10 Hz, physics time) the env's rules run on the UAV's state
(collision, arrival, time limit) and the mine's sensors go to the companion on ``--sensors``
(system 1, component 158) as a companion computer would read them: OBSTACLE_DISTANCE,
DISTANCE_SENSOR per down beam, LANDING_TARGET (from ``MineEnv.sensors``), plus the episode
announcements (``minesar.mavlink.episode``, as deploy.sitl) and LOCAL_POSITION_NED_SYSTEM_GLOBAL_OFFSET (below).
Position and attitude reach the bridge only from ArduPilot (its EKF, from SITL's simulated GPS,
baro, compass and IMU): this process never sends them.

Episodes without restarting the firmware: between episodes the UAV is held, as on a stand
(deploy.sitl does the same); a UAV still moving when its episode ends is braked to rest at
10 m/s² with the accelerometer reading it (``MotorQuad.catch``), so its GPS and IMU agree. At a reset the mine's new start pose is mapped to where the
firmware last saw the vehicle: positions reported to SITL are ``R(yaw_k) * mine + offset_k``, so
the EKF sees no jump in position or heading (a jump would read as a GPS glitch and a compass
error). The transform is announced as LOCAL_POSITION_NED_SYSTEM_GLOBAL_OFFSET (x, y, z = offset,
yaw = yaw_k); the bridge maps ArduPilot's local frame back into the mine's with it.

Start: when ArduCopter's HEARTBEAT (on ``--autopilot``) shows it armed in GUIDED_NOGPS (and, at
stage 2, the UGV armed in OFFBOARD) and its motors lift the vehicle's weight (it spools up over
MOT_SPOOL_TIME first; the bridge sends hover thrust until the start), the stand lets go. A collision
ends the episode and the stand catches the UAV, which stays armed, as after an arrival: every
episode after the first then starts from the same firmware state (armed, flying). Disarming a
crashed UAV (``--disarm-on-crash``: COMMAND_LONG ARM_DISARM 0, 21196, as deploy.sitl does) made
the next episode start from a fresh arming, and on original that start failed far more often
(docs/deploy.md, "The reset glitch").

The UGV (stage 2) stays deploy.sitl's PX4-style rover (``deploy.vehicle.Vehicle``) on ``--ugv``:
the issue is the flight stack; the rover's setpoints are body velocities that a rover firmware
would follow with its own controllers, a separate gap question and a second firmware build.
"""
from __future__ import annotations

import argparse
import json
import math
import socket
import struct
import sys
import time
from collections import Counter
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from deploy import autopilot as ap
from deploy import px4
from deploy.cli import stop_on_signals
from deploy.link import UdpLink
from deploy.quad import MotorQuad, QuadParams
from deploy.sitl import VehicleTelemetry, agent_outcome, announce_end, episode_result
from deploy.vehicle import Vehicle
from minesar.mavlink import DownBeams, FrameReader, FrameWriter, ObstacleSectors, TelemetryEncoder, beam_quaternion
from minesar.mavlink.commands import RateThrustCommand
from minesar.mavlink.episode import AgentOutcome, EpisodeAnnouncer
from minesar.mavlink.ids import (AUTOPILOT_COMPONENT, SENSOR_COMPONENT, UAV_SYSTEM_ID, UGV_SYSTEM_ID, WORLD_COMPONENT,
                                 WORLD_SYSTEM_ID)
from minesar.sim import HOLD
from minesar.sim.env_config import EnvConfig, add_env_arguments, env_from_arguments
from minesar.sim.spec import UAV_DOWN_BEAM_ANGLES_DEG, UAV_FORWARD_BEAM_ANGLES_DEG
from minesar.stats import wilson_interval

M = mavlink2
SERVO_MAGIC, SERVO_FORMAT = 18458, "<HHI16H"
SERVO_SIZE = struct.calcsize(SERVO_FORMAT)


def parse_servo(data: bytes) -> tuple[int, int, tuple[int, ...]] | None:
    """(frame_rate, frame_count, pwm[16]) of a SITL servo packet, or None if it is not one."""
    if len(data) != SERVO_SIZE:
        return None
    magic, rate, count, *pwm = struct.unpack(SERVO_FORMAT, data)
    if magic != SERVO_MAGIC or rate == 0:
        return None
    return rate, count, tuple(pwm)


def _f(v: float) -> str:
    return f"{v:.6g}"


def json_frame(t: float, gyro, accel, pos, vel, quat) -> bytes:
    """One SIM_JSON input line: compact (no spaces after ':'), framed by newlines."""
    v3 = lambda v: "[" + ",".join(_f(c) for c in v) + "]"  # noqa: E731
    return ("\n{\"timestamp\":" + f"{t:.6f}" + ",\"imu\":{\"gyro\":" + v3(gyro) + ",\"accel_body\":" + v3(accel)
            + "},\"position\":" + v3(pos) + ",\"velocity\":" + v3(vel) + ",\"quaternion\":" + v3(quat)
            + "}\n").encode()


class FrameMap:
    """reported = R(yaw) * mine + offset: the mine's frame as the firmware's (continuous) world."""

    def __init__(self) -> None:
        self.yaw, self.ox, self.oy, self.oz = 0.0, 0.0, 0.0, 0.0

    def place(self, mine_pose: tuple[float, float, float, float], reported_pose: tuple[float, float, float, float]):
        """Choose the map so that ``mine_pose`` (x, y, z, yaw) is reported at ``reported_pose``."""
        mx, my, mz, myaw = mine_pose
        rx, ry, rz, ryaw = reported_pose
        self.yaw = math.atan2(math.sin(ryaw - myaw), math.cos(ryaw - myaw))
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.ox, self.oy, self.oz = rx - (c * mx - s * my), ry - (s * mx + c * my), rz - mz

    def vec(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return c * x - s * y, s * x + c * y, z

    def pos(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        a, b, c = self.vec(x, y, z)
        return a + self.ox, b + self.oy, c + self.oz

    def quat(self, w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
        """q_yaw(yaw) (x) q."""
        cw, sz = math.cos(self.yaw / 2), math.sin(self.yaw / 2)
        return cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w


class ExternalDynamics:
    """The env's ``dyn`` while the firmware flies: the UAV state is the motor-level body's, mapped."""

    def __init__(self, quad: MotorQuad) -> None:
        self.quad = quad

    def step(self, u: Any, cmd: Any, dt: float) -> None:  # noqa: ARG002 - the firmware, not cmd, moved it
        q = self.quad
        u.x, u.y, u.z, u.vx, u.vy, u.vz = q.x, q.y, q.z, q.vx, q.vy, q.vz
        u.qw, u.qx, u.qy, u.qz, u.p, u.q, u.r = q.qw, q.qx, q.qy, q.qz, q.wx, q.wy, q.wz


class MineJSONWorld:
    def __init__(self, env: EnvConfig | str, seed: int, autopilot: str, sensors: str, episodes: int | None = None,
                 stage: int = 1, ugv: str | None = None, port: int = 9002, quad: QuadParams | None = None,
                 quiet: bool = False, trace: str | None = None, disarm_on_crash: bool = False) -> None:
        """``env``: the world's `EnvConfig` (a layout name means that layout, fixed)."""
        self.disarm_on_crash = disarm_on_crash
        if stage == 2 and ugv is None:
            raise ValueError("--stage 2 needs --ugv (the UGV stays deploy.sitl's rover)")
        self.env_config = env if isinstance(env, EnvConfig) else EnvConfig(layout=env).validate()
        self.env = self.env_config.make_env(stage=stage)
        self.stage, self.seed, self.episodes, self.quiet = stage, seed, episodes, quiet
        self.quad = MotorQuad(quad)
        self.env.dyn = ExternalDynamics(self.quad)
        self.map = FrameMap()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind(("127.0.0.1", port))
        except OSError as e:
            raise ValueError(f"cannot listen for SITL on 127.0.0.1:{port} ({e.strerror})") from None
        self.sock.settimeout(0.2)
        self.ap_link, self.ap_reader = UdpLink(autopilot), FrameReader()
        self.ap_writer = FrameWriter(WORLD_SYSTEM_ID, WORLD_COMPONENT)  # the world's own id on the autopilot link
        self.sensor_link = UdpLink(sensors)
        self.enc = TelemetryEncoder(UAV_SYSTEM_ID, SENSOR_COMPONENT,
                                    ObstacleSectors(UAV_FORWARD_BEAM_ANGLES_DEG,
                                                    max_distance_m=self.env.layout.uav_forward_range))
        self.announcer = EpisodeAnnouncer(lambda msg: self.sensor_link.send(self.enc.pack(msg)))
        L = self.env.layout
        self.down = DownBeams(UAV_DOWN_BEAM_ANGLES_DEG, L.down_beam_tilt_deg)
        self.down_q = [beam_quaternion(a, L.down_beam_tilt_deg) for a in UAV_DOWN_BEAM_ANGLES_DEG]
        self.ugv = None
        if stage == 2:
            self.ugv = Vehicle("ugv", UdpLink(ugv), UGV_SYSTEM_ID, M.MAV_TYPE_GROUND_ROVER,
                               max_speed=3.0 * self.env.ugv_params.speed_scale, max_yaw_rate=self.env.ugv_params.turn_rate)
            self.ugv.statustext = self._say
            self.ugv_tel = VehicleTelemetry("ugv", UGV_SYSTEM_ID, self.env, None)
        self.dt_ms = 1000.0 / L.control_hz
        self.t = 0.0            # physics time (s), never reset
        self.next_tick = 0.0
        self.tick = 0
        self.episode = -1
        self.state = "waiting"
        self.fc_armed, self.fc_mode, self.fc_heard = False, -1, None
        self.results: list[dict[str, Any]] = []
        self.counts: Counter[str] = Counter()
        self.stop = False
        self.sitl_addr = None
        self.last_frame_count = -1
        self.last_ready = -1e9
        self.uav_crashed = False
        self.trace = open(trace, "w") if trace else None  # one JSON line per tick: what the firmware flew
        self.last_pwm: tuple[int, ...] = (0, 0, 0, 0)

    # ------------------------------------------------------------------ MAVLink
    def _say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """A vehicle's own STATUSTEXT (the rover's armed, failsafe, ...), on the sensor link."""
        self.sensor_link.send(self.enc.pack(M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)))
        self._print(text)

    def _print(self, text: str) -> None:
        if not self.quiet:
            print(f"[mine_json {self.t:8.1f}s] {text}", flush=True)

    @property
    def now_ms(self) -> int:
        return int(round(self.t * 1000))

    def _autopilot_io(self) -> None:
        for data in self.ap_link.recv_all():
            for m in self.ap_reader.read(data):
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == UAV_SYSTEM_ID \
                        and m.get_srcComponent() == AUTOPILOT_COMPONENT:
                    self.fc_armed = bool(m.base_mode & px4.BASE_ARMED)
                    self.fc_mode, self.fc_heard = m.custom_mode, self.t
        if self.ugv is not None:
            self.ugv.receive(self.t * 1000)
            self.ugv.check_failsafe(self.t * 1000)

    def _disarm_autopilot(self) -> None:
        msg = M.MAVLink_command_long_message(UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, px4.CMD_ARM_DISARM, 0, 0,
                                             px4.FORCE_DISARM_MAGIC, 0, 0, 0, 0, 0)
        self.ap_link.send(self.ap_writer.pack(msg))

    def _sensors(self, t_ms: int) -> None:
        env, e = self.env, self.enc
        r = env.sensors("uav")  # the mine's sensors only: position and attitude come from ArduPilot's EKF
        out = [e.obstacle_distance(r.forward_ranges_m, t_ms * 1000)]
        for k, d in enumerate(r.down_ranges_m):
            out.append(e.distance_sensor(k, d, r.down_max_range_m, self.down_q[k], t_ms))
        for tgt in self.down.targets(r.down_ranges_m, r.down_victim, t_ms * 1000):
            out.append(e.landing_target(tgt))
        m = self.map
        out.append(e.pack(M.MAVLink_local_position_ned_system_global_offset_message(t_ms, m.ox, m.oy, m.oz, 0.0, 0.0,
                                                                                    m.yaw)))
        for frame in out:
            self.sensor_link.send(frame)
        if self.ugv is not None:
            if self.tick % 10 == 0:
                self.ugv.heartbeat()
            for frame in self.ugv_tel.frames(env, t_ms):
                self.ugv.send_frame(frame)

    # ------------------------------------------------------------------ episodes
    def _reset(self) -> None:
        q = self.quad
        reported = self.map.pos(q.x, q.y, q.z) + (q.yaw + self.map.yaw,) if self.episode >= 0 else None
        self.episode += 1
        self.env.reset(seed=self.seed + self.episode)
        u = self.env.uav
        if reported is not None:
            self.map.place((u.x, u.y, u.z, u.yaw), reported)
        else:  # first episode: the firmware's world starts at the mine's start pose
            self.map.place((u.x, u.y, u.z, u.yaw), (0.0, 0.0, 0.0, 0.0))
        q.place(u.x, u.y, u.z, u.yaw)
        if self.ugv is not None:
            self.ugv.reset()
        self.state = "waiting"
        self.uav_crashed = False
        self.last_ready = -1e9

    def _tick(self) -> None:
        self._autopilot_io()
        env = self.env
        if self.state == "waiting":
            if self.t - self.last_ready >= 2.0:  # repeated: an announcement is one datagram
                self.last_ready = self.t
                self._print(self.announcer.ready(self.episode, "GUIDED_NOGPS", self.now_ms))
            ugv_ok = self.ugv is None or (self.ugv.armed and self.ugv.offboard)
            lift = sum(self.quad.p.thrust_fraction(p) for p in self.last_pwm[:4]) * self.quad.motor_max
            if self.fc_armed and self.fc_mode == ap.COPTER_GUIDED_NOGPS and ugv_ok \
                    and lift >= 0.95 * self.quad.p.mass * self.quad.p.gravity:
                self.state = "running"
                if self.ugv is not None:
                    self.ugv.in_flight = False
                self._print(self.announcer.start(self.episode, self.now_ms))
        elif self.state == "running":
            actions = {"uav": RateThrustCommand(0, 0, 0, 0.5)} if "uav" in env.agents else {}
            if self.ugv is not None and "ugv" in env.agents:
                cmd = self.ugv.command()
                actions["ugv"] = HOLD if cmd is None else cmd
            active = list(env.agents)
            _, _, term, trunc, _ = env.step_commands(actions)
            for a in active:
                if not (term.get(a) or trunc.get(a)):
                    continue
                outcome = agent_outcome(env, a)
                if outcome is AgentOutcome.COLLIDED:
                    if a == "uav":
                        if self.disarm_on_crash:
                            self._disarm_autopilot()
                        self.uav_crashed = True
                    else:
                        self.ugv.crashed, self.ugv.armed = True, False
                self._print(self.announcer.agent_done(a, outcome, self.now_ms))
                if a == "ugv" and self.ugv is not None:
                    self.ugv.set_mode(px4.MODE_HOLD)
            if not env.agents:
                self._end()
        elif self.state == "ended" and self.t - self.end_t >= 1.0 \
                and (abs(self.quad.qx) + abs(self.quad.qy) < 1e-3 or self.t - self.end_t >= 5.0):
            if self.episodes is not None and len(self.results) >= self.episodes:
                self.stop = True
                return
            self._reset()
        self._sensors(int(round(self.t * 1000)))
        if self.trace:
            q, u = self.quad, self.env.uav
            self.trace.write(json.dumps({"t": round(self.t, 4), "ep": self.episode, "state": self.state,
                                         "armed": self.fc_armed, "mode": self.fc_mode, "pos": [u.x, u.y, u.z],
                                         "vel": [q.vx, q.vy, q.vz], "q": [q.qw, q.qx, q.qy, q.qz],
                                         "rates": [q.wx, q.wy, q.wz], "pwm": list(self.last_pwm[:4])}) + "\n")
        self.tick += 1

    def _end(self) -> None:
        res = episode_result(self.env, self.episode, self.seed + self.episode)
        self.results.append(res)
        self._print(announce_end(self.announcer, self.env, res, self.now_ms))
        self.state, self.end_t = "ended", self.t

    # ------------------------------------------------------------------ physics loop
    def _physics(self, pwm: tuple[int, ...], dt: float) -> None:
        q = self.quad
        free = self.state == "running" and "uav" in self.env.agents and not self.uav_crashed
        if free:
            q.step(pwm, dt)
        elif not q.catch(dt):
            pass  # caught by the stand: braked to rest with the IMU feeling it, so the EKF sees no GPS glitch
        elif self.state == "ended":
            q.right(dt)  # picked up: back to level (gyro reads the turn), so the reset's level pose is no jump
        else:
            q.hold()  # on the stand, holding over the victim once arrived, or crashed

    def _reply(self) -> bytes:
        q, m = self.quad, self.map
        return json_frame(self.t, (q.wx, q.wy, q.wz), q.accel_body, m.pos(q.x, q.y, q.z), m.vec(q.vx, q.vy, q.vz),
                          m.quat(q.qw, q.qx, q.qy, q.qz))

    def run(self) -> dict[str, Any]:
        self._reset()
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                self._autopilot_io()
                continue
            got = parse_servo(data)
            if got is None:
                self.counts["bad_servo_packet"] += 1
                continue
            rate, count, pwm = got
            self.sitl_addr = addr
            if count == self.last_frame_count:  # SITL re-sent a frame it got no answer to: answer again
                self.counts["resent"] += 1
                self.sock.sendto(self._reply(), addr)
                continue
            if count < self.last_frame_count:
                # SITL rebooted: its EKF will take its origin where the vehicle is reported now, so
                # the map restarts there at (0, 0, 0) (no estimator has seen the old frame)
                self.counts["sitl_restarted"] += 1
                q = self.quad
                self.map.place((q.x, q.y, q.z, q.yaw), (0.0, 0.0, 0.0, q.yaw + self.map.yaw))
            self.last_frame_count = count
            dt = min(max(1.0 / rate, 1.0 / 4000.0), 0.02)
            self.last_pwm = pwm
            self._physics(pwm, dt)
            self.t += dt
            if self.t >= self.next_tick:
                self.next_tick += self.dt_ms / 1000.0
                self._tick()
            self.sock.sendto(self._reply(), addr)
        return self.summary()

    def summary(self) -> dict[str, Any]:
        n = len(self.results)
        k = sum(r["success"] for r in self.results)
        lo, hi = wilson_interval(k, n)
        layout = self.env.layout.name if self.env_config.randomize == "none" else self.env_config.layout
        return {"layout": layout, "env": self.env_config.to_dict(), "stage": self.stage, "seed": self.seed, "episodes": n,
                "success_rate": k / n if n else None, "ci95": [lo, hi],
                "uav_arrival_rate": sum(r["uav_arrived"] for r in self.results) / n if n else None,
                "counts": dict(self.counts), "physics_time_s": self.t, "results": self.results}

    def close(self) -> None:
        if self.trace:
            self.trace.close()
        self.sock.close()
        self.ap_link.close()
        self.sensor_link.close()
        if self.ugv is not None:
            self.ugv.link.close()


def main(argv: list[str] | None = None) -> int:
    ap_ = argparse.ArgumentParser(prog="python -m deploy.mine_json", description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    add_env_arguments(ap_, layout_help="builtin layout or YAML file (default: original)")
    ap_.add_argument("--seed", type=int, default=0, help="episode k uses seed SEED+k (default: %(default)s)")
    ap_.add_argument("--episodes", type=int, default=None, help="run N episodes, then exit")
    ap_.add_argument("--stage", type=int, choices=(1, 2), default=1, help="1: UAV only (default); 2: with the UGV")
    ap_.add_argument("--port", type=int, default=9002, help="UDP port SITL's JSON backend sends to (default 9002)")
    ap_.add_argument("--autopilot", default="udpin:127.0.0.1:14560", help="ArduCopter's serial1 (HEARTBEAT, disarm)")
    ap_.add_argument("--sensors", default="udpout:127.0.0.1:14570", help="mine sensors + announcements to the bridge")
    ap_.add_argument("--ugv", default=None, help="UGV link (stage 2), e.g. udpout:127.0.0.1:14541")
    ap_.add_argument("--json", default=None, help="write the summary here at exit")
    ap_.add_argument("--quiet", action="store_true")
    ap_.add_argument("--trace", default=None, help="write the UAV's state per tick (JSON lines) here")
    ap_.add_argument("--disarm-on-crash", action="store_true",
                     help="force-disarm ArduCopter when the UAV collides (default: the stand catches it armed, "
                          "so every episode starts from the same firmware state)")
    ap_.add_argument("--hover-thrust", type=float, default=QuadParams.hover_thrust,
                     help="the body's hover thrust fraction: its maximum thrust is m g / this (default: %(default)s, "
                          "the training vehicle's); set MOT_THST_HOVER to the same")
    args = ap_.parse_args(argv)
    try:
        if args.episodes is not None and args.episodes < 1:
            raise ValueError("--episodes must be >= 1")
        if not 0.05 <= args.hover_thrust <= 0.9:
            raise ValueError(f"--hover-thrust must be in 0.05..0.9, got {args.hover_thrust}")
        world = MineJSONWorld(env_from_arguments(args), args.seed, args.autopilot, args.sensors, args.episodes, args.stage,
                              args.ugv, args.port, quad=QuadParams(hover_thrust=args.hover_thrust), quiet=args.quiet,
                              trace=args.trace, disarm_on_crash=args.disarm_on_crash)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    stop_on_signals(world)
    t0 = time.monotonic()
    try:
        summary = world.run()
    finally:
        world.close()
    summary["wall_s"] = time.monotonic() - t0
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2)
    if summary["episodes"]:
        lo, hi = summary["ci95"]
        print(f"mine_json: {summary['episodes']} episodes, success {summary['success_rate']:.1%} "
              f"(95% CI {lo:.1%} .. {hi:.1%}), physics {summary['physics_time_s']:.0f} s in {summary['wall_s']:.0f} s",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
