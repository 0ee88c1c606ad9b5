"""What a vehicle's sensors and estimator read at one tick, in SI units (``MineEnv.sensors``).

The observation a policy sees is built from the same readings (normalised by the beam ranges);
these are the readings themselves, as a real vehicle's companion would get them: the SITLs
(``deploy.sitl``, ``deploy.mine_json``) stream them as MAVLink telemetry, so nothing outside
``minesar.sim`` turns an observation vector back into metres. Angles in radians, distances in
metres, the local frame NED (x along the tunnel, y right, z down); a range equal to the beam's
``max_range_m`` means nothing within range (or a dropout, with vehicle randomisation).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["UAVReadings", "UGVReadings"]


@dataclass(frozen=True)
class UAVReadings:
    forward_ranges_m: tuple[float, ...]   # per spec.UAV_FORWARD_BEAM_ANGLES_DEG
    forward_max_range_m: float
    down_ranges_m: tuple[float, ...]      # 3-D distance per spec.UAV_DOWN_BEAM_ANGLES_DEG
    down_max_range_m: float
    down_victim: tuple[bool, ...]         # the down beam's return is the victim
    position_m: tuple[float, float, float]          # x, y, z (NED: z = -altitude)
    velocity_m_s: tuple[float, float, float]        # vx, vy, vz (NED)
    quaternion: tuple[float, float, float, float]   # w, x, y, z: body FRD -> local NED
    body_rates_rad_s: tuple[float, float, float]    # p, q, r
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class UGVReadings:
    ranges_m: tuple[float, ...]           # lidar per spec.UGV_BEAM_ANGLES_DEG
    max_range_m: float
    position_m: tuple[float, float, float]          # x, y, 0
    velocity_m_s: tuple[float, float, float]        # NED, from forward speed and heading
    yaw_rad: float
    forward_speed_m_s: float
