"""The training vehicle as a reference model: the policy's rate commands become attitude targets.

The policies were trained on ``minesar.sim.uav``: a first-order rate lag and a hard tilt limit
(25 deg) that cancels rates pushing past it. They learned to command full rates and let that
limit hold the attitude. A real autopilot's rate loop has no such limit and answers later
(ArduCopter: ~68 ms dead time + 34 ms lag against uav.py's 50 ms lag), so the same rate
demands overshoot, and near saturation its mixer trades collective thrust for attitude.

``AttitudeReference`` integrates the policy's commands through the training vehicle's own
attitude dynamics (``minesar.sim.uav.UAVDynamics``, from the manifest's ``uav_params``) and
the bridge sends the resulting attitude, with the reference's body rates as feed-forward, as
the SET_ATTITUDE_TARGET quaternion. The firmware's attitude loop then makes the vehicle follow
the vehicle the policy knows: tilt within the training limit, rates as smooth as the lag makes
them. The reference starts each episode at the measured attitude (the autopilot's frame) and
runs open loop from there; the policy still observes the measured state.
"""
from __future__ import annotations

import dataclasses
from typing import Any

from minesar.mavlink.commands import CommandScales, RateThrustCommand
from minesar.sim.uav import UAVDynamics, UAVParams, UAVState


class AttitudeReference:
    def __init__(self, uav_params: dict[str, Any], scales: CommandScales, control_hz: float) -> None:
        known = {f.name for f in dataclasses.fields(UAVParams)}
        self.dyn = UAVDynamics(UAVParams(**{k: v for k, v in uav_params.items() if k in known}), scales)
        self.dt = 1.0 / float(control_hz)
        self.state = UAVState(0.0, 0.0, 1.0)
        self.started = False

    def reset(self, q: tuple[float, float, float, float], rates: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Start from the measured attitude ``q`` (w, x, y, z; body FRD -> local NED) and body rates."""
        s = UAVState(0.0, 0.0, 1.0)
        s.qw, s.qx, s.qy, s.qz = q
        s.p, s.q, s.r = rates
        self.state, self.started = s, True

    def step(self, cmd: RateThrustCommand) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
        """Advance one control period under ``cmd``: the attitude (w, x, y, z) and body rates to target."""
        if not self.started:
            raise RuntimeError("AttitudeReference.step before reset: the reference starts at a measured attitude")
        s = self.state
        self.dyn.step(s, cmd, self.dt)
        s.x = s.y = s.vx = s.vy = s.vz = 0.0   # only the attitude matters; keep the state bounded
        s.z = -1.0
        return (s.qw, s.qx, s.qy, s.qz), (s.p, s.q, s.r)
