"""The classical baseline: a scripted UAV pilot and a UGV follower.

The UAV pilot knows the mine's geometry (walls, obstacles, where the fork is) but not
the victim's branch. It flies only through the same SET_ATTITUDE_TARGET actions a
policy outputs: a cascaded controller turns a path into body rates and thrust.
It searches the left branch, and the right one if its down beams saw nothing, then
flies over the victim it detected. The UGV follower plans on the same map towards
the UAV's position (which it observes), choosing among the paper's 8 actions.
This proves the dynamics, sensors and limits allow the task, and is the baseline
learned policies are compared against.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from minesar.mavlink.commands import RateThrustCommand, command_to_action
from minesar.sim.env import MineEnv
from minesar.sim.planner import GridPlanner
from minesar.sim.spec import UAV_DOWN_BEAM_ANGLES_DEG, UAV_OBS_SLICES, UGV_ACTIONS

_PLANNERS: dict[tuple[int, float, bool], GridPlanner] = {}


def _planner(env: MineEnv, clearance: float, rocks: bool) -> GridPlanner:
    key = (id(env.world), clearance, rocks)
    if key not in _PLANNERS:
        if len(_PLANNERS) > 16:
            _PLANNERS.clear()
        _PLANNERS[key] = GridPlanner(env.world, clearance, rocks)
    return _PLANNERS[key]


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class _PathFollower:
    def __init__(self, path: list[tuple[float, float]], lookahead: float) -> None:
        self.path, self.lookahead, self.i = path, lookahead, 0

    def target(self, x: float, y: float) -> tuple[float, float]:
        while self.i < len(self.path) - 1 and math.hypot(self.path[self.i][0] - x, self.path[self.i][1] - y) < self.lookahead:
            self.i += 1
        return self.path[self.i]

    def remaining(self, x: float, y: float) -> float:
        gx, gy = self.path[-1]
        return math.hypot(gx - x, gy - y)


class ScriptedUAVPilot:
    """Search the fork and fly over the victim, using layout geometry and the down beams."""

    def __init__(self, env: MineEnv, altitude: float = 2.0, speed: float = 2.5) -> None:
        self.env, self.altitude, self.speed = env, altitude, speed
        self.planner = _planner(env, clearance=env.uav_params.radius + 0.6, rocks=False)
        L = env.layout
        self.goals: list[tuple[float, float]] = []
        for b in (0, 1):
            dx, dy = L.branch_direction(b)
            far = L.branch_length - L.branch_width / 2.0 - 1.0
            self.goals.append((L.x_cross + far * dx, far * dy))
        self.phase = 0            # 0: search branch 0, 1: search branch 1, 2: go to victim
        self.victim_est: tuple[float, float] | None = None
        self.follower: _PathFollower | None = None

    def _replan(self, x: float, y: float, goal: tuple[float, float]) -> None:
        path = self.planner.plan((x, y), goal) or [goal]
        self.follower = _PathFollower(path, lookahead=1.5)

    def act(self, obs: np.ndarray) -> np.ndarray:
        u = self.env.uav
        self._detect(obs)
        if self.follower is None:
            self._replan(u.x, u.y, self.goals[0])
        assert self.follower is not None
        if self.phase < 2 and self.follower.remaining(u.x, u.y) < 1.0:
            self.phase += 1
            if self.phase < 2:
                self._replan(u.x, u.y, self.goals[1])
        tx, ty = self.follower.target(u.x, u.y)
        dist = math.hypot(tx - u.x, ty - u.y)
        goal_dist = self.follower.remaining(u.x, u.y)
        speed = min(self.speed, 0.8 * goal_dist + 0.3)
        vdx, vdy = ((tx - u.x) / dist * speed, (ty - u.y) / dist * speed) if dist > 1e-6 else (0.0, 0.0)
        yaw_des = math.atan2(vdy, vdx) if speed > 0.4 else u.yaw
        return self._control(vdx, vdy, yaw_des)

    def _detect(self, obs: np.ndarray) -> None:
        flags = obs[UAV_OBS_SLICES["down_victim"]]
        if not flags.any():
            return
        u, L = self.env.uav, self.env.layout
        ranges = obs[UAV_OBS_SLICES["down_ranges"]]
        tilt = math.radians(L.down_beam_tilt_deg)
        pts = []
        for k in np.flatnonzero(flags):
            s = float(ranges[k]) * L.uav_down_range * math.cos(tilt)
            az = u.yaw + math.radians(UAV_DOWN_BEAM_ANGLES_DEG[k])
            pts.append((u.x + (s + L.victim_radius) * math.cos(az), u.y + (s + L.victim_radius) * math.sin(az)))
        est = (float(np.mean([p[0] for p in pts])), float(np.mean([p[1] for p in pts])))
        first = self.victim_est is None
        if first or math.hypot(est[0] - self.victim_est[0], est[1] - self.victim_est[1]) > 0.5:  # type: ignore[index]
            self.victim_est = est
            self.phase = 2
            self._replan(u.x, u.y, est)

    def _control(self, vdx: float, vdy: float, yaw_des: float) -> np.ndarray:
        env, u, P = self.env, self.env.uav, self.env.uav_params
        kv, kz, katt, kyaw = 2.0, 2.0, 8.0, 2.0
        ax = kv * (vdx - u.vx) + P.drag * vdx
        ay = kv * (vdy - u.vy) + P.drag * vdy
        z_des = -self.altitude
        az = kz * (z_des - u.z) - 1.5 * u.vz
        f = (ax, ay, az - P.gravity)               # required specific force (z down)
        fn = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
        b3d = (-f[0] / fn, -f[1] / fn, -f[2] / fn)
        qw, qx, qy, qz = u.qw, u.qx, u.qy, u.qz
        R = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ])
        b3 = R[:, 2]
        e_body = R.T @ np.cross(b3, b3d)
        thrust_force = P.mass * fn * float(np.dot(b3, b3d))   # project the need onto the current thrust axis
        thrust = float(np.clip(thrust_force / env.dyn.max_thrust, 0.0, 1.0))
        yaw_rate = kyaw * _wrap(yaw_des - u.yaw)
        cmd = RateThrustCommand(roll_rate=katt * float(e_body[0]), pitch_rate=katt * float(e_body[1]),
                                yaw_rate=yaw_rate, thrust=thrust)
        return np.clip(command_to_action(cmd, env.command_scales), -1.0, 1.0)


class ScriptedUGVFollower:
    """Drive towards the UAV on the map with the 8 discrete actions, keeping clear of rocks."""

    def __init__(self, env: MineEnv, replan_every: int = 5) -> None:
        self.env = env
        self.planner = _planner(env, clearance=env.ugv_params.radius + 0.35, rocks=True)
        self.replan_every = replan_every
        self.k = 0
        self.follower: _PathFollower | None = None

    def act(self, obs: np.ndarray) -> int:
        g, u = self.env.ugv, self.env.uav
        # the UAV's position comes from what the UGV observes: its own pose + the relative vector
        if self.follower is None or self.k % self.replan_every == 0:
            path = self.planner.plan((g.x, g.y), (u.x, u.y))
            self.follower = _PathFollower(path or [(u.x, u.y)], lookahead=1.2)
        self.k += 1
        tx, ty = self.follower.target(g.x, g.y)
        err = _wrap(math.atan2(ty - g.y, tx - g.x) - g.yaw)
        dist_uav = math.hypot(u.x - g.x, u.y - g.y)
        remaining = self.follower.remaining(g.x, g.y) if dist_uav > 0.5 else 0.0
        turn = 0 if abs(err) < 0.12 else (1 if err > 0 else -1)
        if abs(err) > 0.8 or remaining < 2.0:
            speed = 0.75
        elif remaining > 6.0 and abs(err) < 0.3:
            speed = 3.0
        else:
            speed = 1.5
        if speed == 0.75 and turn == 0:
            turn = 1 if err > 0 else -1
        for i, (s, t) in enumerate(UGV_ACTIONS):
            if s == speed and t == turn:
                return i
        return 1


def run_scripted_episode(env: MineEnv, seed: int, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode of the scripted pair; returns the final infos and returns."""
    obs, infos = env.reset(seed=seed, options=options)
    pilot, follower = ScriptedUAVPilot(env), ScriptedUGVFollower(env)
    last = {a: infos[a] for a in infos}
    while env.agents:
        acts: dict[str, Any] = {}
        if "uav" in env.agents:
            acts["uav"] = pilot.act(obs["uav"])
        if "ugv" in env.agents:
            acts["ugv"] = follower.act(obs["ugv"])
        obs, rew, term, trunc, infos = env.step(acts)
        last.update(infos)
    return {"infos": last, "returns": dict(env.returns), "success": env.task_success, "steps": env.t,
            "collided": any(env.outcome[a]["collided"] for a in env.outcome)}
