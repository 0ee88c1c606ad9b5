"""The companion-computer flight bridge: telemetry in, ONNX policies, setpoints out.

Per vehicle, the bridge
- builds the observation only from received telemetry (``minesar.mavlink.observation``, which
  assembles it with the env's own functions);
- acts once per telemetry tick (the vehicle's LOCAL_POSITION_NED closes a tick), stamping the
  setpoint with the tick's time_boot_ms; the UGV waits (at most 50 ms) for the UAV's position of
  the same tick, which its observation needs;
- streams setpoints before asking for OFFBOARD (PX4 refuses OFFBOARD without a live stream),
  arms, switches to OFFBOARD once per episode and never fights a mode change it did not ask for
  (failsafe or operator);
- holds the UAV (DO_SET_MODE HOLD, no more setpoints) when it arrives; stops sending when a
  vehicle's telemetry is older than ``stale_s`` so the vehicle's own failsafe takes over, and
  gives up (exit code 3) when a vehicle is silent for ``lost_s``.
Episodes follow the world's episode protocol (``minesar.mavlink.episode``: NAMED_VALUE_INT
``ep_ready`` / ``ep_start`` / ``uav_done`` / ``ugv_done`` / ``ep_ok`` / ``ep_fail``; the STATUSTEXTs
beside them are only logged); a vehicle that never announces is flown as one sortie. No torch: onnxruntime, pymavlink, numpy.

The autopilot is recognised from its HEARTBEAT (``deploy.autopilot``): PX4 is flown in OFFBOARD;
ArduCopter in GUIDED_NOGPS after the bridge has checked (and if need be set, through the
parameter protocol) GUID_OPTIONS bit 3 and ATC_ANGLE_BOOST = 0. If they cannot be set it
refuses to fly (``VehicleRefused``), because the same thrust would mean something else.
With ``uav_sensors`` the UAV's mine sensors and the episode announcements come on a second link
(a companion's own sensors; ``deploy.mine_json``), position and attitude from the autopilot; a
LOCAL_POSITION_NED_SYSTEM_GLOBAL_OFFSET on that link maps the autopilot's local frame into the
mine's (``mine = R(-yaw) (local - offset)``).
"""
from __future__ import annotations

import math
import select
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from deploy import px4
from deploy.autopilot import HOVER_PARAM, PX4, Profile, profile_for
from deploy.envelope import TiltGuard
from deploy.link import UdpLink
from deploy.manifest import history_steps, load_manifest, ugv_command_table
from deploy.runtime import OnnxPolicy
from deploy.tlog import TlogWriter
from minesar.mavlink import FrameReader, FrameWriter, TelemetryDecoder
from minesar.mavlink.commands import CommandEncoder, CommandScales, RateThrustCommand, action_to_command
from minesar.mavlink.episode import (AgentDone, AgentOutcome, EpisodeEnd, EpisodeEvent, EpisodeMessageError,
                                     EpisodeReady, EpisodeStart, decode_episode)
from minesar.mavlink.ids import (AUTOPILOT_COMPONENT, BRIDGE_COMPONENT, BRIDGE_SYSTEM_ID, UAV_SYSTEM_ID,
                                 UGV_SYSTEM_ID)
from minesar.mavlink.ugv_setpoint import UGVSetpoint, encode_ugv_setpoint
from minesar.mavlink.observation import SensorGeometry, UAVObserver, UGVObserver
from minesar.mavlink.telemetry import Attitude, AttitudeQuaternion, LocalPositionNED
from minesar.rotation import same_hemisphere, yaw_rad
from minesar.sim.history import FrameHistory
from minesar.stats import percentile, wilson_interval

M = mavlink2
BRIDGE_SYSTEM = BRIDGE_SYSTEM_ID
_UGV_WAIT_S = 0.05
RETRY_S = 0.5
PARAM_ATTEMPTS = 8  # x RETRY_S: how long the bridge tries to read/set a required parameter
STAND_TARGETS = ("attitude", "rates")


def _to_mine(item: Any, off: tuple[float, float, float, float]) -> Any:
    """An autopilot telemetry item in the mine's frame: ``mine = R(-yaw) (local - offset)``."""
    ox, oy, oz, yaw = off
    c, s = math.cos(yaw), math.sin(yaw)
    if isinstance(item, LocalPositionNED):
        dx, dy = item.x - ox, item.y - oy
        return LocalPositionNED(c * dx + s * dy, -s * dx + c * dy, item.z - oz, c * item.vx + s * item.vy,
                                -s * item.vx + c * item.vy, item.vz, item.time_boot_ms)
    if isinstance(item, AttitudeQuaternion):
        cw, sz = math.cos(yaw / 2), math.sin(-yaw / 2)  # q_yaw(-yaw) (x) q
        w, x, y, z = item.w, item.x, item.y, item.z
        return AttitudeQuaternion(cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w, item.rollspeed,
                                  item.pitchspeed, item.yawspeed, item.time_boot_ms)
    if isinstance(item, Attitude):
        return Attitude(item.roll, item.pitch, math.atan2(math.sin(item.yaw - yaw), math.cos(item.yaw - yaw)),
                        item.rollspeed, item.pitchspeed, item.yawspeed, item.time_boot_ms)
    return item


def _to_local_q(q: tuple[float, float, float, float], off: tuple[float, float, float, float] | None
                ) -> tuple[float, float, float, float]:
    """A mine-frame attitude in the autopilot's local frame (``_to_mine``'s inverse): q_yaw(yaw) (x) q."""
    if off is None:
        return q
    yaw = off[3]
    cw, sz = math.cos(yaw / 2), math.sin(yaw / 2)
    w, x, y, z = q
    return (cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w)


class VehicleLost(RuntimeError):
    """A vehicle stopped talking (or never started)."""


class VehicleRefused(RuntimeError):
    """The bridge will not fly this vehicle as configured (unknown autopilot, a setting it needs)."""


@dataclass
class VehicleSide:
    """What the bridge knows of one vehicle and what it last sent it."""

    name: str
    link: UdpLink
    system_id: int
    reader: FrameReader
    writer: FrameWriter
    decoder: TelemetryDecoder
    armed: bool = False
    mode: int = -1
    heard: float | None = None        # wall time of the last valid frame
    telemetry: float | None = None    # wall time of the last telemetry item
    acted_tick: int = -1
    sending: bool = False             # streaming setpoints this episode
    standing: bool = False            # its part ended: the stand's target until the next start (Profile.stand_after_end)
    offboard_done: bool = False       # OFFBOARD reached (or asked and accepted) this episode
    last_request: float = 0.0
    requested_mode: int | None = None  # the DO_SET_MODE awaiting its ACK
    setpoints_sent: int = 0
    stale_reported: bool = False
    profile: Profile | None = None    # from the first autopilot HEARTBEAT
    params: dict[str, float] | None = None  # PARAM_VALUEs heard (name -> value)
    params_ok: bool = False           # the profile's required parameters are as needed
    param_attempts: int = 0
    param_asked: float = 0.0
    streams_asked: float = 0.0
    last_text: str = ""
    frame_offset: tuple[float, float, float, float] | None = None  # x, y, z, yaw: autopilot local -> mine
    seen_ids: set[int] | None = None  # message ids heard from the autopilot itself (component 1)
    arm_refused_since: float | None = None  # wall time of the first refused arming since the last success
    reboots: int = 0


class FlightBridge:
    def __init__(self, policy_dir: str | Path, uav: str, ugv: str | None = None, signing_key: bytes | None = None,
                 episodes: int | None = None, tlog: str | Path | None = None, stale_s: float = 0.5,
                 lost_s: float = 3.0, connect_timeout_s: float = 30.0, log: Callable[[str], None] = print,
                 uav_sensors: str | None = None, tilt_guard: bool | None = None,
                 reboot_stuck_s: float | None = None, stand_target: str = "attitude") -> None:
        self.manifest = load_manifest(policy_dir)
        d = Path(policy_dir)
        agents = self.manifest["agents"]
        geom = SensorGeometry.from_dict(self.manifest["sensors"])
        self.scales = CommandScales.from_dict(agents["uav"]["action"]["command_scales"])
        # a policy trained on stacked frames flies on the same stack, one frame per setpoint tick
        ages = history_steps(self.manifest, "uav")
        self.uav_frames = FrameHistory("uav", ages) if len(ages) > 1 else None
        self.policies = {"uav": OnnxPolicy(d / agents["uav"]["model"]["file"], "uav", frames=len(ages))}
        self.uav_obs = UAVObserver(geom)
        self.ugv_obs = UGVObserver(geom)
        self.sides: dict[str, VehicleSide] = {"uav": self._side("uav", uav, UAV_SYSTEM_ID, signing_key)}
        if ugv is not None:
            if "ugv" not in agents:
                raise ValueError(f"{policy_dir}: no UGV model in the manifest, cannot fly --ugv")
            self.policies["ugv"] = OnnxPolicy(d / agents["ugv"]["model"]["file"], "ugv")
            self.ugv_table = ugv_command_table(self.manifest)
            self.sides["ugv"] = self._side("ugv", ugv, UGV_SYSTEM_ID, signing_key)
        self.uav_encoder = CommandEncoder(BRIDGE_SYSTEM, BRIDGE_COMPONENT, UAV_SYSTEM_ID, AUTOPILOT_COMPONENT,
                                          signing_key)
        self.sensor_link = UdpLink(uav_sensors) if uav_sensors else None
        # None: keep the training vehicle's tilt limit for autopilots that do not (ArduPilot), not for PX4
        self.tilt_guard_mode = tilt_guard
        # simulation only: reboot an ArduPilot that has refused to arm this long (its EKF after a
        # crash); never set against a real vehicle
        self.reboot_stuck_s = reboot_stuck_s
        self.tilt_guard = TiltGuard(float(self.manifest["vehicle"]["uav_params"]["max_tilt_deg"]), lookahead_s=0.15)
        # the vehicle's hover throttle over the policy's: 1 for PX4 (deploy.sitl is the training
        # vehicle); for ArduCopter from MOT_THST_HOVER once read (_preflight): an airframe with more
        # thrust to spare than the training vehicle hovers at a lower throttle, and the policy's
        # thrust is scaled so that its hover is the vehicle's
        self.thrust_scale = 1.0
        # ArduPilot before the start: "attitude" (level at the measured heading) or "rates" (zero rates)
        if stand_target not in STAND_TARGETS:
            raise ValueError(f"stand_target must be one of {STAND_TARGETS}, got {stand_target!r}")
        self.stand_target = stand_target
        self.sensor_reader = FrameReader(signing_key)
        self.episodes_wanted = episodes
        self.stale_s, self.lost_s, self.connect_timeout_s = stale_s, lost_s, connect_timeout_s
        self.tlog = TlogWriter(tlog) if tlog else None
        self.log = log
        self.running = False          # the world is stepping (prev actions advance with ticks)
        self._uav_q_last: tuple[float, float, float, float] | None = None  # _training_sign's reference
        self.announced = False        # the vehicle speaks the SITL's episode protocol
        self.episode: int | None = None
        self.episode_outcomes: dict[str, AgentOutcome] = {}  # this episode's agents that are done
        self.results: list[dict[str, Any]] = []
        self.latency_ms: dict[str, list[float]] = {a: [] for a in self.sides}
        self.stop = False
        self._reset_actions()
        self._ugv_pending: tuple[int, float] | None = None

    def _side(self, name: str, spec: str, sysid: int, key: bytes | None) -> VehicleSide:
        return VehicleSide(name, UdpLink(spec), sysid, FrameReader(key), FrameWriter(BRIDGE_SYSTEM, BRIDGE_COMPONENT, key),
                           TelemetryDecoder(source_system=sysid))

    def _reset_actions(self) -> None:
        self.uav_frames_started = False   # the next episode's first frame refills the history
        self.uav_sent = np.zeros(4, np.float32)
        self.uav_prev = np.zeros(4, np.float32)
        self.ugv_sent = -1
        self.ugv_prev = -1

    # ------------------------------------------------------------------ sending
    def _send(self, side: VehicleSide, frame: bytes) -> None:
        side.link.send(frame)
        if self.tlog:
            self.tlog.write(frame)

    def _request_mode(self, side: VehicleSide, mode: int) -> None:
        side.requested_mode = mode
        self._command(side, px4.CMD_DO_SET_MODE, *side.profile.mode_params(mode))

    def _command(self, side: VehicleSide, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        msg = M.MAVLink_command_long_message(side.system_id, AUTOPILOT_COMPONENT, cmd, 0, *p)
        self._send(side, side.writer.pack(msg))
        side.last_request = time.monotonic()

    def _send_uav(self, tick: int, t_recv: float) -> None:
        side = self.sides["uav"]
        # (an autopilot not yet recognised from its HEARTBEAT gets the PX4 contract's rates)
        level_hold = self.announced and (not self.running or side.standing) and side.profile not in (None, PX4)
        a = self.uav_obs.attitude
        if level_hold:
            # ArduPilot flies what it gets at once (no OFFBOARD-style gate): until the episode
            # starts, a level attitude at the measured heading and hover thrust. A rate command
            # would let its attitude target drift from the pose the stand holds, and the error
            # would wind up its integrators until the motors saturate (and never lift to start)
            act = np.zeros(4, np.float32)
            cmd = RateThrustCommand(0.0, 0.0, 0.0, self.scales.hover_thrust)
        else:
            obs = self.uav_obs.observation(self.uav_prev)
            if self.uav_frames is not None:   # the episode's history starts at its first running tick
                if self.running and self.uav_frames_started:
                    obs = self.uav_frames.push(obs)
                else:
                    obs = self.uav_frames.reset(obs)
                    self.uav_frames_started = self.running
            act = np.clip(self.policies["uav"].act(obs), -1.0, 1.0).astype(np.float32)
            cmd = action_to_command(act, self.scales)
            guard = self.tilt_guard_mode if self.tilt_guard_mode is not None else side.profile is not PX4
            if guard and a is not None:
                cmd = self.tilt_guard.apply(cmd, (a.w, a.x, a.y, a.z), (a.rollspeed, a.pitchspeed, a.yawspeed))
        if self.thrust_scale != 1.0:
            cmd = RateThrustCommand(cmd.roll_rate, cmd.pitch_rate, cmd.yaw_rate, min(1.0, cmd.thrust * self.thrust_scale))
        if level_hold and a is not None and self.stand_target == "attitude":
            yaw = yaw_rad(a.w, a.x, a.y, a.z)
            level = _to_local_q((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), side.frame_offset)
            frame = self.uav_encoder.encode_attitude(level, cmd, tick & 0xFFFFFFFF)
        else:
            frame = self.uav_encoder.encode(cmd, tick & 0xFFFFFFFF)
        self._send(side, frame)
        self.latency_ms["uav"].append((time.perf_counter() - t_recv) * 1e3)
        self.uav_sent = act
        self.sides["uav"].setpoints_sent += 1

    def _send_ugv(self, tick: int, t_recv: float) -> None:
        side = self.sides["ugv"]
        uav_pos = self.uav_obs.position or LocalPositionNED(0, 0, 0, 0, 0, 0)
        obs = self.ugv_obs.observation(uav_pos, self.ugv_prev)
        a = int(self.policies["ugv"].act(obs))
        vx, yaw_rate = self.ugv_table[a]
        msg = encode_ugv_setpoint(UGVSetpoint(vx, yaw_rate), tick & 0xFFFFFFFF, side.system_id)
        self._send(side, side.writer.pack(msg))
        self.latency_ms["ugv"].append((time.perf_counter() - t_recv) * 1e3)
        self.ugv_sent = a
        side.setpoints_sent += 1

    # ------------------------------------------------------------------ receiving
    def _on_frame(self, side: VehicleSide, m: mavlink2.MAVLink_message, t_recv: float) -> None:
        if m.get_srcSystem() != side.system_id:
            return
        side.heard = time.monotonic()
        if m.get_srcComponent() == AUTOPILOT_COMPONENT:
            if side.seen_ids is None:
                side.seen_ids = set()
            side.seen_ids.add(m.get_msgId())
        t = m.get_type()
        if t == "HEARTBEAT":
            if m.autopilot == M.MAV_AUTOPILOT_INVALID or m.get_srcComponent() != AUTOPILOT_COMPONENT:
                return  # another component of that system (camera, companion, ...)
            if side.profile is None:
                side.profile = profile_for(m)
                if side.profile is None:
                    raise VehicleRefused(f"{side.name} (system {side.system_id}): autopilot {m.autopilot} is neither "
                                         f"PX4 ({M.MAV_AUTOPILOT_PX4}) nor ArduPilot ({M.MAV_AUTOPILOT_ARDUPILOTMEGA})")
                if side.profile is not PX4:
                    self.log(f"[bridge] {side.name}: {side.profile.name} (MAV_TYPE {m.type}), flying in "
                             f"{side.profile.mode_names(side.profile.fly_mode)}")
            side.armed = bool(m.base_mode & px4.BASE_ARMED)
            if side.mode != m.custom_mode and side.mode != -1:
                self.log(f"[bridge] {side.name} mode {side.profile.mode_names(m.custom_mode)}"
                         f"{' armed' if side.armed else ''}")
            side.mode = m.custom_mode  # offboard_done comes from our own request's ACK: a heartbeat may be stale
            if not self.announced and side.armed and side.mode == side.profile.fly_mode:
                self.running = True
        elif t == "COMMAND_ACK":
            if m.command == px4.CMD_ARM_DISARM and m.result == px4.ACCEPTED and side.sending:
                side.armed = True  # the bridge only ever asks to arm
                side.arm_refused_since = None
            elif m.command == px4.CMD_ARM_DISARM and side.arm_refused_since is None:
                side.arm_refused_since = time.monotonic()
            if m.command == px4.CMD_DO_SET_MODE and side.profile is not None:
                if m.result == px4.ACCEPTED and side.requested_mode == side.profile.fly_mode and side.sending:
                    side.offboard_done = True
                side.requested_mode = None
        elif t == "LOCAL_POSITION_NED_SYSTEM_GLOBAL_OFFSET":
            side.frame_offset = (m.x, m.y, m.z, m.yaw)
        elif t == "PARAM_VALUE":
            if side.params is None:
                side.params = {}
            side.params[m.param_id] = float(m.param_value)  # ArduPilot sends values C-cast
        elif t == "PARAM_ERROR":
            req = next((r for r in side.profile.required if r.name == m.param_id), None) if side.profile else None
            if req is not None and m.error in (M.MAV_PARAM_ERROR_READ_ONLY, M.MAV_PARAM_ERROR_PERMISSION_DENIED,
                                               M.MAV_PARAM_ERROR_DOES_NOT_EXIST):
                raise VehicleRefused(self._param_refusal(side, req, f"the vehicle answered PARAM_ERROR {m.error}"))
        elif t == "NAMED_VALUE_INT":
            try:
                event = decode_episode(m)
            except EpisodeMessageError as e:
                side.reader.rejected["bad_episode_message"] += 1
                self.log(f"[bridge] {side.name}: dropped a malformed episode message ({e})")
                return
            if event is not None:
                self._on_episode(event)
        elif t == "STATUSTEXT":
            self._on_status(side, m.text if isinstance(m.text, str) else m.text.decode(errors="replace"))
        else:
            item = side.decoder.convert(m)
            if item is None:
                return
            if side.frame_offset is not None:
                item = _to_mine(item, side.frame_offset)
            if isinstance(item, AttitudeQuaternion) and side.name == "uav":
                item = self._training_sign(item)
            side.telemetry = time.monotonic()
            if side.stale_reported:
                self.log(f"[bridge] {side.name} telemetry back")
                side.stale_reported = False
            obs = self.uav_obs if side.name == "uav" else self.ugv_obs
            obs.update(item)
            if isinstance(item, LocalPositionNED):
                self._on_tick(side, int(item.time_boot_ms), t_recv)

    def _training_sign(self, a: AttitudeQuaternion) -> AttitudeQuaternion:
        """The UAV's attitude with the sign the training world gives it: q and -q are one
        attitude but two observations (the policy reads w, x, y, z). The world starts every
        episode at w > 0 (a start heading within +-90 deg) and integrates continuously, so: w >= 0
        until the episode starts, then the sign nearest the last one. An autopilot's own sign,
        or a frame map turned by more than 180 deg (ArduCopter's, after episodes that turned it),
        would otherwise hand the policy -q (docs/deploy.md, "The quaternion's sign")."""
        ref = self._uav_q_last if self.running and self._uav_q_last is not None else (1.0, 0.0, 0.0, 0.0)
        q = (a.w, a.x, a.y, a.z)
        self._uav_q_last = signed = same_hemisphere(q, ref)
        if signed is q:
            return a
        w, x, y, z = signed
        return replace(a, w=w, x=x, y=y, z=z)

    def _on_tick(self, side: VehicleSide, tick: int, t_recv: float) -> None:
        if tick <= side.acted_tick:
            return
        side.acted_tick = tick
        if side.name == "uav":
            if self.running:
                self.uav_prev = self.uav_sent
            if side.sending and self.uav_obs.ready():
                self._send_uav(tick, t_recv)
            if self._ugv_pending and self._ugv_pending[0] <= tick:
                self._act_ugv(*self._ugv_pending)
        else:
            if self.running:
                self.ugv_prev = self.ugv_sent
            uav_tick = self.uav_obs.tick_ms
            if uav_tick is not None and uav_tick >= tick:
                self._act_ugv(tick, t_recv)
            else:
                self._ugv_pending = (tick, t_recv)

    def _act_ugv(self, tick: int, t_recv: float) -> None:
        self._ugv_pending = None
        side = self.sides.get("ugv")
        if side is not None and side.sending and self.ugv_obs.ready():
            self._send_ugv(tick, t_recv)

    def _on_status(self, side: VehicleSide, text: str) -> None:
        """STATUSTEXT is for people: logged, never acted on (episodes come as NAMED_VALUE_INTs)."""
        text = text.rstrip("\x00")
        if text.startswith(("Failsafe", "uav", "ugv")):
            self.log(f"[vehicle] {text}")
        elif side.profile is not PX4 and not text.startswith("ep ") and text != side.last_text:
            side.last_text = text  # ArduPilot's own messages (PreArm: ...), once each
            self.log(f"[{side.name}] {text}")

    def _on_episode(self, event: EpisodeEvent) -> None:
        """The world's episode protocol (``minesar.mavlink.episode``)."""
        self.announced = True
        if isinstance(event, AgentDone):
            s = self.sides.get(event.agent)
            if s is not None:
                self.episode_outcomes[event.agent] = event.outcome
                if s.sending and s.profile is not None and s.profile.stand_after_end:
                    s.standing = True  # keeps sending: the stand's level target
                else:
                    if s.sending and event.outcome is AgentOutcome.ARRIVED:
                        self._request_mode(s, s.profile.hold_mode)
                    s.sending = False
        elif isinstance(event, EpisodeReady):
            k = event.index
            if self.episode == k:
                return
            self.episode, self.running = k, False
            self.episode_outcomes = {}
            self._reset_actions()
            for s in self.sides.values():
                s.sending, s.offboard_done, s.last_request, s.setpoints_sent = True, False, 0.0, 0
                s.standing = False
                s.requested_mode = None
        elif isinstance(event, EpisodeStart):
            self.running = True
        elif isinstance(event, EpisodeEnd):
            k = event.index
            self.running = False
            for s in self.sides.values():
                s.sending = s.standing  # a standing UAV keeps the stand's target until the next ready
            if not any(r["episode"] == k for r in self.results):
                outcomes = {a: o.name.lower() for a, o in self.episode_outcomes.items()}
                self.results.append({"episode": k, "success": event.success, "outcomes": outcomes})
                n = len(self.results)
                ok = sum(r["success"] for r in self.results)
                detail = " ".join(f"{a}={o}" for a, o in outcomes.items())
                self.log(f"[bridge] episode {k}: {'success' if event.success else 'failure'} ({detail}) "
                         f"| {ok}/{n} = {ok / n:.1%}")

    # ------------------------------------------------------------------ loop
    def _param_refusal(self, side: VehicleSide, req, why: str) -> str:
        have = (side.params or {}).get(req.name)
        now = "never reported" if have is None else f"is {have:g}"
        if not req.settable:
            return (f"{side.name} ({side.profile.name}): {req.name} {now} ({why}). {req.why}. Refusing to fly: "
                    f"check it on the vehicle (e.g. MAVProxy: param show {req.name})")
        want = req.fix(have if have is not None else 0.0)
        return (f"{side.name} ({side.profile.name}): {req.name} {now} and could not be set to {want:g} ({why}). "
                f"{req.why}. Refusing to fly: set it on the vehicle (e.g. MAVProxy: param set {req.name} {want:g})")

    def _preflight(self, side: VehicleSide) -> None:
        """What a profile needs before the first setpoint: telemetry streams, required parameters."""
        prof, now = side.profile, time.monotonic()
        if prof is None:
            return
        missing = [i for i in prof.streams if i not in (side.seen_ids or ())]
        if missing and now - side.streams_asked > 2 * RETRY_S:
            side.streams_asked = now
            interval_us = 1e6 / float(self.manifest["control_hz"])
            for msg_id in missing:
                self._command(side, px4.CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_us)
        if side.params_ok or not prof.required or now - side.param_asked < RETRY_S:
            return
        seen = side.params or {}
        missing = [r for r in prof.required if not (r.name in seen and r.ok(seen[r.name]))]
        if not missing:
            side.params_ok = True
            hover = seen.get(HOVER_PARAM)
            if side.name == "uav" and hover is not None:
                self.thrust_scale = hover / self.scales.hover_thrust
            self.log(f"[bridge] {side.name}: " + ", ".join(f"{r.name}={seen[r.name]:g}" for r in prof.required)
                     + (f" (thrust x{self.thrust_scale:.3g}: the policy hovers at {self.scales.hover_thrust:g})"
                        if hover is not None else ""))
            return
        fixed = next((r for r in missing if r.name in seen and not r.settable), None)
        if fixed is not None:
            raise VehicleRefused(f"{side.name} ({prof.name}): {fixed.name} is {seen[fixed.name]:g}, outside what the "
                                 f"bridge can fly with: {fixed.why}. Refusing to fly")
        if side.param_attempts >= PARAM_ATTEMPTS:
            r = missing[0]
            why = "no PARAM_VALUE answered" if r.name not in seen else "the vehicle kept the old value"
            raise VehicleRefused(self._param_refusal(side, r, f"{why} within {PARAM_ATTEMPTS * RETRY_S:g} s"))
        for r in missing:
            if r.name in seen:  # set from the value read, so other bits (GUID_OPTIONS) are kept
                kind = M.MAV_PARAM_TYPE_INT32 if r.integer else M.MAV_PARAM_TYPE_REAL32
                msg = M.MAVLink_param_set_message(side.system_id, AUTOPILOT_COMPONENT, r.name.encode(),
                                                  r.fix(seen[r.name]), kind)
            else:
                msg = M.MAVLink_param_request_read_message(side.system_id, AUTOPILOT_COMPONENT, r.name.encode(), -1)
            self._send(side, side.writer.pack(msg))
        side.param_attempts += 1
        side.param_asked = now

    def _sequence(self, side: VehicleSide) -> None:
        """Arm and switch to the profile's flying mode (retries every 0.5 s). PX4: arm once setpoints
        stream, then OFFBOARD (it refuses OFFBOARD without them). ArduPilot: GUIDED_NOGPS, then arm."""
        prof = side.profile
        if prof is None or (prof.required and not side.params_ok):
            return
        if not side.sending or time.monotonic() - side.last_request < RETRY_S:
            return
        if side.offboard_done and not self.running and side.mode != prof.fly_mode \
                and time.monotonic() - side.last_request > 4 * RETRY_S:
            side.offboard_done = False  # fell out before the start (e.g. a failsafe while waiting): ask again
        if prof.mode_before_arm:
            if (self.reboot_stuck_s is not None and side.arm_refused_since is not None and not side.armed
                    and time.monotonic() - side.arm_refused_since > self.reboot_stuck_s):
                self.log(f"[bridge] {side.name}: arming refused for {self.reboot_stuck_s:g} s: rebooting the autopilot")
                self._command(side, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
                side.reboots += 1
                side.arm_refused_since, side.params_ok, side.param_attempts, side.seen_ids = None, False, 0, None
                side.offboard_done, side.mode = False, -1
                side.last_request = time.monotonic() + 5.0  # let it boot
                return
            if not side.offboard_done:
                self._request_mode(side, prof.fly_mode)
            elif not side.armed:
                self._command(side, px4.CMD_ARM_DISARM, 1.0)
        elif not side.armed:
            if side.setpoints_sent > 0:
                self._command(side, px4.CMD_ARM_DISARM, 1.0)
        elif not side.offboard_done and side.setpoints_sent >= 3:
            self._request_mode(side, prof.fly_mode)

    def _check_links(self, started: float) -> None:
        now = time.monotonic()
        for s in self.sides.values():
            if s.heard is None:
                if now - started > self.connect_timeout_s:
                    raise VehicleLost(f"no MAVLink from {s.name} (system {s.system_id}) on {s.link.spec} "
                                      f"within {self.connect_timeout_s:.0f} s")
                continue
            if now - s.heard > self.lost_s:
                raise VehicleLost(f"{s.name} lost: nothing heard for {now - s.heard:.1f} s on {s.link.spec}")
            if s.telemetry is not None and now - s.telemetry > self.stale_s and not s.stale_reported:
                s.stale_reported = True
                self.log(f"[bridge] {s.name} telemetry stale (> {self.stale_s} s): not sending setpoints")

    def _fresh(self, side: VehicleSide) -> bool:
        return side.telemetry is not None and time.monotonic() - side.telemetry <= self.stale_s

    def run(self) -> dict[str, Any]:
        started = time.monotonic()
        # Setpoints only ever answer a telemetry tick: when telemetry stops, so do they, and the
        # vehicle's failsafe takes over. A vehicle that never announces episodes is flown as one
        # sortie from the start.
        for s in self.sides.values():
            s.sending = True
        links = {s.link.fileno(): (s, s.link, s.reader) for s in self.sides.values()}
        if self.sensor_link is not None:
            links[self.sensor_link.fileno()] = (self.sides["uav"], self.sensor_link, self.sensor_reader)
        while not self.stop:
            ready, _, _ = select.select(list(links), [], [], 0.01)
            for fd in ready:
                side, link, reader = links[fd]
                for data in link.recv_all():
                    t_recv = time.perf_counter()
                    if self.tlog:
                        self.tlog.write(data)
                    for m in reader.read(data):
                        self._on_frame(side, m, t_recv)
            if self._ugv_pending and time.perf_counter() - self._ugv_pending[1] > _UGV_WAIT_S:
                self._act_ugv(*self._ugv_pending)
            self._check_links(started)
            for s in self.sides.values():
                if s.heard is not None:
                    self._preflight(s)
                if self._fresh(s):
                    self._sequence(s)
            if self.episodes_wanted is not None and len(self.results) >= self.episodes_wanted:
                break
        return self.summary()

    def summary(self) -> dict[str, Any]:
        n = len(self.results)
        k = sum(r["success"] for r in self.results)
        lo, hi = wilson_interval(k, n)
        lat = {a: {"p50_ms": percentile(v, 50), "p99_ms": percentile(v, 99), "n": len(v)}
               for a, v in self.latency_ms.items()}
        inf = {a: {"p50_us": percentile(p.times_us, 50), "p99_us": percentile(p.times_us, 99), "n": len(p.times_us)}
               for a, p in self.policies.items()}
        return {"episodes": n, "successes": k, "success_rate": k / n if n else None, "ci95": [lo, hi],
                "latency_telemetry_to_setpoint": lat, "onnx_inference": inf,
                "refused": {a: dict(s.reader.rejected) for a, s in self.sides.items()},
                "unknown_ranges": dict(self.uav_obs.counts + self.ugv_obs.counts),
                "tilt_guard_limited": self.tilt_guard.limited,
                "autopilot_reboots": {a: s.reboots for a, s in self.sides.items()},
                "provenance": self.manifest.get("provenance", {}), "results": self.results}

    def close(self) -> None:
        for s in self.sides.values():
            s.link.close()
        if self.sensor_link is not None:
            self.sensor_link.close()
        if self.tlog:
            self.tlog.close()
