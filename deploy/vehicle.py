"""One simulated autopilot's MAVLink side: arming, PX4 modes, offboard rules, failsafe, ACKs.

What it enforces, as PX4 does on its offboard link:
- OFFBOARD is accepted only while a valid setpoint stream is live (a setpoint within the
  last ``loss_timeout_s``, PX4's COM_OF_LOSS_T, 0.5 s); otherwise TEMPORARILY_REJECTED.
- In OFFBOARD, setpoints older than ``loss_timeout_s`` trigger the failsafe: mode HOLD (the UAV
  holds altitude and position, the UGV stops) and a STATUSTEXT saying so.
- Arming is refused when the vehicle has crashed in this episode; disarming a flying UAV is
  refused unless forced (param2 = 21196); a forced disarm cuts the motors.
- With a signing key every incoming frame must carry a valid MAVLink 2 signature; the rest is
  refused and counted by reason (``unsigned``, ``bad_signature``, ...), never acted on.
- UAV setpoints go through ``CommandDecoder``, the decoder the training env uses; UGV setpoints
  are SET_POSITION_TARGET_LOCAL_NED with a body-frame velocity and a yaw rate, decoded by
  ``minesar.mavlink.ugv_setpoint`` (the bridge's encoder's counterpart).
- Ground stations: the parameter protocol (``deploy.params``) over the vehicle's real settings
  (``COM_OF_LOSS_T``, rate / speed limits, ...); MISSION_REQUEST_LIST answered with MISSION_COUNT 0
  (no missions), a mission upload refused (MISSION_ACK UNSUPPORTED).
Clock: the vehicle's boot time in ms (simulated time), so rules hold at any ``--speed``.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from deploy import px4
from deploy.link import UdpLink
from deploy.params import Param, ParamServer
from minesar.mavlink import FrameReader, FrameWriter
from minesar.mavlink.commands import CommandDecoder, RateThrustCommand
from minesar.mavlink.ids import AUTOPILOT_COMPONENT
from minesar.mavlink.ugv_setpoint import SetpointRefused, decode_ugv_setpoint
from minesar.sim.ugv import UGVVelocity

M = mavlink2
MOTORS_OFF = RateThrustCommand(0.0, 0.0, 0.0, 0.0)
_S = M  # SYS_STATUS sensor bits: only what the simulated vehicle really has (docs/deploy.md)
_UAV_SENSORS = (_S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | _S.MAV_SYS_STATUS_SENSOR_PROXIMITY | _S.MAV_SYS_STATUS_SENSOR_LASER_POSITION
                | _S.MAV_SYS_STATUS_SENSOR_EXTERNAL_GROUND_TRUTH | _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_UGV_SENSORS = (_S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | _S.MAV_SYS_STATUS_SENSOR_PROXIMITY | _S.MAV_SYS_STATUS_SENSOR_EXTERNAL_GROUND_TRUTH
                | _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
# Health is a "no failure" bitmap (MAVLink: 0 = error). There is no fence, so no fence breach:
# the GEOFENCE health bit stays set with the fence neither present nor enabled, as ArduPilot
# reports it (libraries/GCS_MAVLink/GCS.cpp); ground stations (MAVProxy) read a cleared bit as
# "fence breach".
_NO_FAILURE = _S.MAV_SYS_STATUS_GEOFENCE


class Vehicle:
    """A MAVLink vehicle (system ``system_id``, the autopilot component) on one UDP link."""

    def __init__(self, name: str, link: UdpLink, system_id: int, mav_type: int, signing_key: bytes | None = None,
                 loss_timeout_s: float = 0.5, max_speed: float = 3.0, max_yaw_rate: float = 1.0) -> None:
        self.name, self.link, self.system_id, self.mav_type = name, link, system_id, mav_type
        self.writer = FrameWriter(system_id, AUTOPILOT_COMPONENT, signing_key)
        self.reader = FrameReader(signing_key)
        self.refused: Counter[str] = self.reader.rejected  # frames and commands refused, by reason
        self.decoder = CommandDecoder(target_system=system_id, target_component=AUTOPILOT_COMPONENT)  # frames already authenticated
        self.loss_timeout_ms = loss_timeout_s * 1000.0
        self.max_speed, self.max_yaw_rate = max_speed, max_yaw_rate
        self.speed_limit, self.yaw_rate_limit = max_speed, max_yaw_rate  # UGV: settable, within the physical maxima
        self.rate_limits = [math.radians(220.0), math.radians(220.0), math.radians(200.0)]  # UAV: PX4's defaults
        self.statustext: Callable[[str, int], None] = lambda text, sev: None  # set by the world
        self.accepted_setpoints = 0
        self.params = ParamServer(self._parameters(), self.send)
        self.reset()

    def _parameters(self) -> list[Param]:
        """The vehicle's settings, named as PX4 names them; each changes what the vehicle does."""
        def attr(name: str, scale: float = 1.0) -> tuple[Callable[[], float], Callable[[float], None]]:
            return (lambda: getattr(self, name) * scale), (lambda v: setattr(self, name, v / scale))
        ps = [Param("MAV_SYS_ID", lambda: self.system_id, integer=True, doc="MAVLink system id (read-only)"),
              Param("MAV_TYPE", lambda: self.mav_type, integer=True, doc="MAV_TYPE (read-only)"),
              Param("COM_OF_LOSS_T", *attr("loss_timeout_ms", 1e-3), minimum=0.1, maximum=60.0,
                    doc="s without setpoints after which OFFBOARD fails over to HOLD")]
        if self.name == "uav":
            for k, axis in enumerate(("ROLL", "PITCH", "YAW")):
                ps.append(Param(f"MC_{axis}RATE_MAX", (lambda k=k: math.degrees(self.rate_limits[k])),
                                (lambda v, k=k: self.rate_limits.__setitem__(k, math.radians(v))),
                                minimum=1.0, maximum=1800.0, doc=f"deg/s, limit on commanded {axis.lower()} rate"))
        else:
            ps.append(Param("RO_SPEED_LIM", *attr("speed_limit"), minimum=0.0, maximum=self.max_speed,
                            doc="m/s, limit on commanded forward speed (<= the vehicle's maximum)"))
            ps.append(Param("RO_YAW_RATE_LIM", *attr("yaw_rate_limit", 180.0 / math.pi), minimum=0.0,
                            maximum=math.degrees(self.max_yaw_rate), doc="deg/s, limit on commanded yaw rate"))
        return ps

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """New episode: disarmed, HOLD, no setpoint, not crashed."""
        self.armed = False
        self.mode = px4.MODE_HOLD
        self.setpoint: RateThrustCommand | UGVVelocity | None = None
        self.setpoint_ms: float | None = None
        self.setpoint_tag_ms = -1  # time_boot_ms the last setpoint carried (lockstep matching)
        self.crashed = False
        self.in_flight = False  # the world sets it (UAV in the air with the episode running)
        self.failsafe = False

    @property
    def offboard(self) -> bool:
        return self.mode == px4.MODE_OFFBOARD

    def setpoint_live(self, now_ms: float) -> bool:
        return self.setpoint_ms is not None and now_ms - self.setpoint_ms <= self.loss_timeout_ms

    def set_mode(self, mode: int, why: str | None = None) -> None:
        if mode != self.mode and why:
            self.statustext(f"{self.name}: {px4.mode_name(mode)} ({why})", M.MAV_SEVERITY_INFO)
        self.mode = mode

    def check_failsafe(self, now_ms: float) -> None:
        if self.offboard and not self.setpoint_live(now_ms):
            self.failsafe = True
            self.mode = px4.MODE_HOLD
            what = "holding altitude and position" if self.name == "uav" else "stopped"
            self.statustext(f"Failsafe {self.name}: offboard lost, {what}", M.MAV_SEVERITY_CRITICAL)

    def command(self) -> RateThrustCommand | UGVVelocity | None:
        """What the autopilot executes now: a setpoint, ``None`` for HOLD, motors off when disarmed."""
        if not self.armed:
            return MOTORS_OFF if self.name == "uav" and self.in_flight else None
        sp = self.setpoint
        if not self.offboard or sp is None:
            return None
        if isinstance(sp, RateThrustCommand):
            lr, lp, ly = self.rate_limits
            return RateThrustCommand(max(-lr, min(lr, sp.roll_rate)), max(-lp, min(lp, sp.pitch_rate)),
                                     max(-ly, min(ly, sp.yaw_rate)), sp.thrust)
        return UGVVelocity(max(-self.speed_limit, min(self.speed_limit, sp.speed)),
                           max(-self.yaw_rate_limit, min(self.yaw_rate_limit, sp.yaw_rate)))

    # ------------------------------------------------------------------ receive
    def receive(self, now_ms: float) -> None:
        for data in self.link.recv_all():
            for m in self.reader.read(data):
                self._handle(m, now_ms)

    def _handle(self, m: mavlink2.MAVLink_message, now_ms: float) -> None:
        t = m.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if m.target_system not in (0, self.system_id):
                return
            self._command(m, now_ms)
        elif t == "FILE_TRANSFER_PROTOCOL":
            if m.target_system in (0, self.system_id):
                self._ftp_nak(m)
        elif t.startswith(("PARAM_", "MISSION_")):
            if getattr(m, "target_system", 0) not in (0, self.system_id) \
                    or getattr(m, "target_component", 0) not in (0, AUTOPILOT_COMPONENT):
                return
            if not self.params.handle(m):
                self._mission(m)
        elif t == "SET_ATTITUDE_TARGET":
            if self.name != "uav":
                self.refused["setpoint_for_other_vehicle"] += 1
                return
            got = self.decoder.decode(bytes(m.get_msgbuf()))
            for reason, n in self.decoder.rejected.items():
                if n:
                    self.refused[reason] += n
            self.decoder.rejected.clear()
            if got:
                self._accept_setpoint(got[-1], m.time_boot_ms, now_ms)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if self.name != "ugv":
                self.refused["setpoint_for_other_vehicle"] += 1
                return
            v = self._ugv_setpoint(m)
            if v is not None:
                self._accept_setpoint(v, m.time_boot_ms, now_ms)

    def _accept_setpoint(self, sp: RateThrustCommand | UGVVelocity, tag_ms: int, now_ms: float) -> None:
        self.setpoint, self.setpoint_ms, self.setpoint_tag_ms = sp, now_ms, int(tag_ms)
        self.accepted_setpoints += 1

    def _ugv_setpoint(self, m: mavlink2.MAVLink_message) -> UGVVelocity | None:
        try:
            sp = decode_ugv_setpoint(m, self.system_id)
        except SetpointRefused as e:
            self.refused[e.reason] += 1
            return None
        speed = max(-self.max_speed, min(self.max_speed, sp.forward_m_s))  # a unicycle: vy, vz cannot be followed
        return UGVVelocity(speed, max(-self.max_yaw_rate, min(self.max_yaw_rate, sp.yaw_rate_rad_s)))

    def _mission(self, m: mavlink2.MAVLink_message) -> None:
        """No missions (of any type: mission, fence, rally): an empty list, uploads refused."""
        t, src = m.get_type(), (m.get_srcSystem(), m.get_srcComponent())
        if t == "MISSION_REQUEST_LIST":
            self.send(M.MAVLink_mission_count_message(*src, 0, m.mission_type))
        elif t == "MISSION_COUNT":
            self.send(M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_UNSUPPORTED, m.mission_type))
        elif t == "MISSION_CLEAR_ALL":
            self.send(M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_ACCEPTED, m.mission_type))

    def _ftp_nak(self, m: mavlink2.MAVLink_message) -> None:
        """No MAVLink FTP: every request gets a NAK (FileNotFound for an open, else UnknownCommand),
        so a ground station that tries FTP first (MAVProxy's parameter download) falls back at once
        instead of waiting for its timeout."""
        req = bytes(m.payload)
        seq, session, opcode = int.from_bytes(req[0:2], "little"), req[2], req[3]
        error = 10 if opcode in (4, 6, 7) else 7  # OpenFileRO / OpenFileWO / CreateFile: FileNotFound
        nak = bytearray(251)
        nak[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        nak[2], nak[3], nak[4], nak[5], nak[12] = session, 129, 1, opcode, error  # opcode 129 = NAK, size 1
        self.send(M.MAVLink_file_transfer_protocol_message(0, m.get_srcSystem(), m.get_srcComponent(), list(nak)))

    def _command(self, m: mavlink2.MAVLink_message, now_ms: float) -> None:
        cmd = m.command
        for k in ("param1", "param2", "param3", "param4"):  # MAVSDK leaves unused params NaN
            if not math.isfinite(getattr(m, k)):
                setattr(m, k, 0.0)
        result = px4.UNSUPPORTED
        if cmd == px4.CMD_ARM_DISARM:
            result = self._arm(m.param1 >= 0.5, int(m.param2) == px4.FORCE_DISARM_MAGIC)
        elif cmd == px4.CMD_DO_SET_MODE:
            result = self._set_mode(m, now_ms)
        elif cmd in (px4.CMD_REQUEST_MESSAGE, px4.CMD_REQUEST_CAPABILITIES):
            msg_id = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd == px4.CMD_REQUEST_CAPABILITIES else int(m.param1)
            result = self.on_request(msg_id)
        elif cmd == px4.CMD_SET_MESSAGE_INTERVAL:
            result = px4.ACCEPTED  # streams run at their stated rates (docs/deploy.md)
        if result != px4.ACCEPTED:
            self.refused[f"command_{cmd}_{px4.RESULT_NAMES.get(result, result)}"] += 1
        self.send(M.MAVLink_command_ack_message(cmd, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def on_request(self, msg_id: int) -> int:
        """Answer MAV_CMD_REQUEST_MESSAGE; the world overrides what it can send."""
        return px4.DENIED

    def _arm(self, arm: bool, force: bool) -> int:
        if arm:
            if self.crashed:
                self.statustext(f"{self.name}: arming denied, vehicle crashed", M.MAV_SEVERITY_WARNING)
                return px4.DENIED
            if not self.armed:
                self.armed = True
                self.statustext(f"{self.name}: armed", M.MAV_SEVERITY_INFO)
            return px4.ACCEPTED
        if self.armed and self.in_flight and not force:
            self.statustext(f"{self.name}: disarm denied in flight", M.MAV_SEVERITY_WARNING)
            return px4.DENIED
        if self.armed:
            self.armed = False
            self.statustext(f"{self.name}: disarmed{' (forced)' if force else ''}", M.MAV_SEVERITY_INFO)
        return px4.ACCEPTED

    def _set_mode(self, m: mavlink2.MAVLink_message, now_ms: float) -> int:
        if not int(m.param1) & px4.BASE_CUSTOM:
            return px4.UNSUPPORTED
        mode = px4.mode_from_command(m.param2, m.param3)
        if mode == px4.MODE_OFFBOARD:
            if self.crashed:
                return px4.DENIED
            if not self.setpoint_live(now_ms):
                self.statustext(f"{self.name}: offboard denied, no setpoint stream", M.MAV_SEVERITY_WARNING)
                return px4.TEMPORARILY_REJECTED
            self.failsafe = False
            self.set_mode(mode)
            return px4.ACCEPTED
        if mode == px4.MODE_HOLD:
            self.set_mode(px4.MODE_HOLD)
            return px4.ACCEPTED
        return px4.UNSUPPORTED

    # ------------------------------------------------------------------ send
    def send(self, msg: mavlink2.MAVLink_message) -> None:
        self.link.send(self.writer.pack(msg))

    def send_frame(self, frame: bytes) -> None:
        self.link.send(frame)

    def heartbeat(self) -> None:
        base = px4.BASE_CUSTOM | (px4.BASE_ARMED if self.armed else 0)
        if self.crashed:
            state = M.MAV_STATE_EMERGENCY
        elif self.failsafe:
            state = M.MAV_STATE_CRITICAL
        else:
            state = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        self.send(M.MAVLink_heartbeat_message(self.mav_type, M.MAV_AUTOPILOT_PX4, base, self.mode, state, 3))

    def sys_status(self) -> None:
        s = _UAV_SENSORS if self.name == "uav" else _UGV_SENSORS
        health = (s if not self.crashed else 0) | _NO_FAILURE
        self.send(M.MAVLink_sys_status_message(s, s, health, 100, 16000, -1, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0))

    def extended_sys_state(self) -> None:
        if self.name == "uav":
            landed = M.MAV_LANDED_STATE_IN_AIR if self.in_flight and not self.crashed else M.MAV_LANDED_STATE_ON_GROUND
            vtol = M.MAV_VTOL_STATE_MC
        else:
            landed, vtol = M.MAV_LANDED_STATE_ON_GROUND, M.MAV_VTOL_STATE_UNDEFINED
        self.send(M.MAVLink_extended_sys_state_message(vtol, landed))

    def status(self, text: str, severity: int) -> None:
        self.send(M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))

