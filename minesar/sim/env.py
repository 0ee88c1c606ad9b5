"""The two-agent mine search env (PettingZoo Parallel API, agents ``uav`` and ``ugv``).

Episode rules (the paper leaves these open; decided here):
- Stage 1: only the UAV acts (``env.agents == ["uav"]``); the UGV stands at its start.
  The episode ends when the UAV arrives, collides or the time limit passes.
- Stage 2: both act. When the UAV arrives first its own episode ends (terminated, it
  got r_arrive) and it holds position over the victim, still visible to the UGV,
  which carries on. If the UAV collides, the UGV's episode is cut (truncated: not its
  doing, and it has nobody left to follow). If the UGV arrives or collides, its episode
  ends and the UAV flies on until its own ends, so a UGV that crashes early in stage 2
  does not starve the UAV of experience. The env episode ends when both have ended.
  Success = the UGV within theta_1 of the victim.
- Continuous UAV actions outside [-1, 1] are clipped (the MAVLink scales assume the
  range); NaN/inf, a wrong shape or an unknown agent raise ValueError.
- Every UAV action is packed into a MAVLink 2 SET_ATTITUDE_TARGET and decoded by the
  simulated autopilot before it reaches the dynamics (``mavlink=False`` bypasses the
  bytes, for measuring their cost only).
- Two entries, as PettingZoo splits a base world from its thin API class (multiwalker_base.py
  and multiwalker.py), here as two methods of one class over one private ``_advance``:
  ``step`` is the PettingZoo API and takes exactly the declared action spaces (anything else,
  an autopilot command included, is a ValueError); ``step_commands`` is the world's entry for
  what autopilots execute, so the SITL vehicles (``deploy.sitl``, ``deploy.mine_json``) drive
  this same env: for the UAV a ``RateThrustCommand`` already decoded from a received
  SET_ATTITUDE_TARGET, for the UGV a ``UGVVelocity`` (body speed + yaw rate, from
  SET_POSITION_TARGET_LOCAL_NED), and for either ``HOLD``: the autopilot holds position
  (failsafe, HOLD mode), the vehicle does not move. ``sensors(agent)`` is the public sensing
  side: the readings observations are built from, in metres and radians
  (``minesar.sim.readings``), what the SITLs stream as telemetry.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from minesar.mavlink.commands import (CommandDecoder, CommandEncoder, CommandScales, RateThrustCommand,
                                      action_to_command, command_to_action)
from minesar.rotation import roll_pitch_yaw_rad
from minesar.sim.history import ONE_FRAME, FrameHistory, check_history_steps
from minesar.sim.layout import JITTER_RANGES, LAYOUT_RANGES, MINE_RANGES, Layout, jitter_layout, range_overrides, load_layout, random_layout, random_mine
from minesar.sim.readings import UAVReadings, UGVReadings
from minesar.sim.rewards import RewardParams, uav_terms, ugv_terms
from minesar.sim.spec import (UAV_DOWN_BEAM_ANGLES_DEG, UAV_FORWARD_BEAM_ANGLES_DEG, UGV_ACTIONS,
                              UGV_BEAM_ANGLES_DEG, UGV_NUM_ACTIONS, stage_agents, uav_observation, ugv_observation)
from minesar.sim.uav import UAVDynamics, UAVParams, UAVState
from minesar.sim.ugv import UGVParams, UGVState, UGVVelocity, ugv_move, ugv_step
from minesar.sim.vehicle_noise import EpisodeVehicle, VehicleRandomization
from minesar.sim.world import MineWorld

_RAD = math.pi / 180.0



class _Hold:
    """The autopilot holds position this step (HOLD mode or failsafe): no motion, no new action."""

    _instance: "_Hold | None" = None

    def __new__(cls) -> "_Hold":
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "HOLD"


HOLD = _Hold()
_FWD = tuple(a * _RAD for a in UAV_FORWARD_BEAM_ANGLES_DEG)
_DOWN = tuple(a * _RAD for a in UAV_DOWN_BEAM_ANGLES_DEG)
_UGV = tuple(a * _RAD for a in UGV_BEAM_ANGLES_DEG)


def _obs_space(agent: str, history_steps: tuple[int, ...] = ONE_FRAME) -> spaces.Box:
    """One frame's bounds, repeated for each stacked frame."""
    big = 1e4
    if agent == "uav":
        nf, nd = len(_FWD), len(_DOWN)
        low = [0.0] * (nf + 2 * nd) + [-big, -big, -big] + [-1.0] * 4 + [-1.0] * 4
        high = [1.0] * (nf + 2 * nd) + [big, big, big] + [1.0] * 4 + [1.0] * 4
    else:
        n = len(_UGV)
        low = [0.0] * n + [-big, -big] + [-1.0] + [-big, -big] + [-1.0, -1.0] + [0.0] * UGV_NUM_ACTIONS
        high = [1.0] * n + [big, big] + [1.0] + [big, big] + [1.0, 1.0] + [1.0] * UGV_NUM_ACTIONS
    k = len(history_steps)
    return spaces.Box(np.array(low * k, np.float32), np.array(high * k, np.float32), dtype=np.float32)


def _table_index(v: UGVVelocity, params: UGVParams, tol: float = 1e-3) -> int:
    """The Table I action a velocity setpoint is (within ``tol``), else -1 (not one of them)."""
    for i, (speed, turn) in enumerate(UGV_ACTIONS):
        if abs(v.speed - speed * params.speed_scale) <= tol and abs(v.yaw_rate - turn * params.turn_rate) <= tol:
            return i
    return -1


def _metres(fractions: Any, max_range: float) -> tuple[float, ...]:
    """Beam fractions as the observation holds them (float32) -> metres."""
    return tuple((np.asarray(fractions, np.float32).astype(np.float64) * max_range).tolist())


class MineEnv(ParallelEnv):
    metadata = {"render_modes": ["rgb_array"], "name": "minesar_mine_v0", "render_fps": 10}

    def __init__(self, layout: str | Layout = "original", stage: int = 2, seed: int | None = None,
                 render_mode: str | None = None, *, rewards: RewardParams | None = None,
                 uav_params: UAVParams | None = None, ugv_params: UGVParams | None = None,
                 command_scales: CommandScales | None = None, mavlink: bool = True,
                 randomize_layout: bool | dict = False, randomize_obstacles: bool | dict = False, randomize_mine: bool | dict = False,
                 vehicle_randomization: VehicleRandomization | dict | None = None,
                 uav_history_steps: tuple[int, ...] = ONE_FRAME, uav_history_blank_past: bool = False) -> None:
        stage_agents(stage)  # refuses a stage other than 1 or 2
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.base_layout = load_layout(layout) if not isinstance(layout, Layout) else layout
        self.stage = stage
        self.render_mode = render_mode
        self.rewards = rewards or RewardParams()
        self.uav_params = uav_params or UAVParams()
        self.ugv_params = ugv_params or UGVParams()
        self.command_scales = command_scales or CommandScales()
        self.use_mavlink = mavlink
        # dicts are range overrides of the generator (a recipe's ranges, experiments.dr_falloff's)
        self.randomize_layout, self.randomize_obstacles, self.randomize_mine = (
            range_overrides(name, value, known) if isinstance(value, dict) else value
            for name, value, known in (("randomize_layout", randomize_layout, LAYOUT_RANGES),
                                       ("randomize_obstacles", randomize_obstacles, JITTER_RANGES),
                                       ("randomize_mine", randomize_mine, MINE_RANGES)))
        if sum(map(bool, (randomize_layout, randomize_obstacles, randomize_mine))) > 1:
            raise ValueError("randomize_layout, randomize_obstacles and randomize_mine: choose one")
        if isinstance(vehicle_randomization, dict):
            vehicle_randomization = VehicleRandomization.from_dict(vehicle_randomization)
        self.vehicle_randomization = vehicle_randomization
        self.vehicle: EpisodeVehicle | None = None  # this episode's vehicle (None: the nominal one)
        self._cmd_queue: deque[RateThrustCommand] = deque()
        self.possible_agents = ["uav", "ugv"]
        self.agents: list[str] = []
        # the UAV's frames at these ages, stacked newest first (minesar.sim.history)
        self.uav_history_steps = check_history_steps(uav_history_steps, "uav_history_steps")
        # blank_past: the past frames are zeros until the run's history starts (env.uav_history_from_stage)
        self._uav_frames = (FrameHistory("uav", self.uav_history_steps, blank_past=uav_history_blank_past)
                            if self.uav_history_steps != ONE_FRAME else None)
        self.observation_spaces = {a: _obs_space(a, self.uav_history_steps if a == "uav" else ONE_FRAME)
                                   for a in self.possible_agents}
        self.action_spaces = {
            "uav": spaces.Box(-1.0, 1.0, (4,), np.float32),
            "ugv": spaces.Discrete(UGV_NUM_ACTIONS),
        }
        self._seed = seed
        self.np_random = np.random.default_rng(seed)
        self._build(self.base_layout)
        self.dyn = UAVDynamics(self.uav_params, self.command_scales)
        self.encoder = CommandEncoder()
        self.decoder = CommandDecoder()
        self.uav = UAVState(*self.layout.uav_start)
        self.ugv = UGVState(*self.layout.ugv_start)
        self.victim_branch = 0
        self.trajectory: dict[str, list[tuple[float, ...]]] = {"uav": [], "ugv": []}
        self.mavlink_dropped = 0

    # ------------------------------------------------------------------ setup
    def _build(self, layout: Layout) -> None:
        self.layout = layout
        self.world = MineWorld(layout)
        self.dt = 1.0 / layout.control_hz
        self.max_steps = layout.max_steps
        self._tilt = layout.down_beam_tilt_deg * _RAD

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    def manifest(self) -> dict[str, Any]:
        """What an exported policy needs to fly: command scales, rates, sensor geometry."""
        L = self.layout
        return {
            "command_scales": self.command_scales.to_dict(),
            "control_hz": L.control_hz,
            "uav_params": dataclasses.asdict(self.uav_params),
            "sensors": {
                "uav_forward_beam_angles_deg": list(UAV_FORWARD_BEAM_ANGLES_DEG),
                "uav_down_beam_angles_deg": list(UAV_DOWN_BEAM_ANGLES_DEG),
                "uav_forward_range": L.uav_forward_range, "uav_down_range": L.uav_down_range,
                "down_beam_tilt_deg": L.down_beam_tilt_deg,
                "ugv_beam_angles_deg": list(UGV_BEAM_ANGLES_DEG), "ugv_lidar_range": L.ugv_lidar_range,
            },
        }

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        rng = self.np_random
        if self.randomize_layout:
            ranges = self.randomize_layout if isinstance(self.randomize_layout, dict) else {}
            self._build(random_layout(int(rng.integers(2**31)), self.base_layout, **ranges))
        elif self.randomize_obstacles:  # the paper's protocol: same geometry, obstacles and starts redrawn
            ranges = self.randomize_obstacles if isinstance(self.randomize_obstacles, dict) else {}
            self._build(jitter_layout(int(rng.integers(2**31)), self.base_layout, **ranges))
        elif self.randomize_mine:  # every geometric field a mine varies, and the start poses
            ranges = self.randomize_mine if isinstance(self.randomize_mine, dict) else {}
            self._build(random_mine(int(rng.integers(2**31)), self.base_layout, **ranges))
        options = options or {}
        branch = options.get("victim_branch")
        if branch is None:
            branch = int(rng.integers(2))
        if branch not in (0, 1):
            raise ValueError(f"options.victim_branch: must be 0 or 1, got {branch!r}")
        self.victim_branch = int(branch)
        self.victim = self.world.place_victim(self.victim_branch)
        L = self.layout
        j = L.start_jitter
        ux, uy, ua = L.uav_start
        gx, gy = L.ugv_start
        self.uav = UAVState(ux + rng.uniform(-j, j), uy + rng.uniform(-j, j), ua, math.radians(L.uav_start_yaw_deg))
        self.ugv = UGVState(gx + rng.uniform(-j, j), gy + rng.uniform(-j, j), math.radians(L.ugv_start_yaw_deg))
        self.t = 0
        self.uav_done = False
        self.ugv_done = self.stage == 1
        self.uav_prev_action = np.zeros(4, np.float32)
        self.ugv_prev_action = -1
        self.d_cross = math.hypot(self.victim[0] - L.x_cross, self.victim[1])
        self._uav_d = self._dist(self.uav.x, self.uav.y)
        self._ugv_d = self._dist(self.ugv.x, self.ugv.y)
        self.agents = list(stage_agents(self.stage))
        self.returns = {"uav": 0.0, "ugv": 0.0}
        self.outcome = {a: {"arrived": False, "collided": False, "timeout": False} for a in self.possible_agents}
        self.trajectory = {"uav": [(self.uav.x, self.uav.y, self.uav.altitude)], "ugv": [(self.ugv.x, self.ugv.y)]}
        self._last_cmd = RateThrustCommand(0.0, 0.0, 0.0, self.command_scales.hover_thrust)
        self._draw_vehicle(rng)
        obs = {a: self._observe(a) for a in self.agents}
        if self._uav_frames is not None:
            obs["uav"] = self._uav_frames.reset(obs["uav"])
        return obs, {a: self._info(a) for a in self.agents}

    def _draw_vehicle(self, rng: np.random.Generator) -> None:
        """This episode's vehicle: drawn last in reset, so the episode's other draws do not move."""
        if self.vehicle_randomization is None:
            self.vehicle = None
            return
        v = self.vehicle = self.vehicle_randomization.draw(rng)
        P = self.uav_params
        self.dyn = UAVDynamics(dataclasses.replace(P, mass=P.mass * v.mass_factor, rate_tau=v.rate_tau,
                                                   rate_delay_s=v.rate_delay or P.rate_delay_s,
                                                   yaw_rate_tau=P.yaw_rate_tau if v.yaw_rate_tau is None
                                                   else v.yaw_rate_tau),
                               self.command_scales)
        self.dyn.max_thrust = P.mass * P.gravity / self.command_scales.hover_thrust  # sized for the nominal mass
        hover = RateThrustCommand(0.0, 0.0, 0.0, self.command_scales.hover_thrust)
        self._cmd_queue = deque([hover] * v.latency)

    def _sense(self, ranges, max_range: float) -> tuple[Any, Any]:
        """Ranges through this episode's randomised sensor; the nominal vehicle's callers skip it,
        so the common path pays nothing."""
        assert self.vehicle is not None
        return self.vehicle.corrupt(ranges, max_range, self.np_random)

    def _dist(self, x: float, y: float) -> float:
        return math.hypot(x - self.victim[0], y - self.victim[1])

    def _check_agents(self, given: Any, what: str) -> None:
        if not isinstance(given, dict):
            raise ValueError(f"{what}: expected a dict keyed by agent, got {type(given).__name__}")
        for a in given:
            if a not in self.possible_agents:
                raise ValueError(f"{what}: unknown agent {a!r} (agents: {self.possible_agents})")
        for a in self.agents:
            if a not in given:
                raise ValueError(f"{what}[{a!r}]: missing for an active agent")

    def _check_actions(self, actions: dict) -> dict:
        """Policy actions, exactly the declared action spaces: UAV 4 finite numbers (clipped to
        [-1, 1]), UGV one Table I index. An autopilot command is refused here: it is a world
        command (``step_commands``), not an action."""
        self._check_agents(actions, "actions")
        out: dict[str, Any] = {}
        for a in self.agents:
            raw = actions[a]
            if raw is HOLD or isinstance(raw, (RateThrustCommand, UGVVelocity)):
                raise ValueError(f"actions[{a!r}]: {raw!r} is an autopilot command, not in the action space "
                                 f"{self.action_spaces[a]}; world commands go through step_commands()")
        if "uav" in self.agents:
            act = np.asarray(actions["uav"], dtype=np.float64)
            if act.shape != (4,):
                raise ValueError(f"actions['uav']: expected shape (4,), got {act.shape}")
            if not np.all(np.isfinite(act)):
                raise ValueError(f"actions['uav']: non-finite values {act.tolist()}")
            out["uav"] = np.clip(act, -1.0, 1.0)
        if "ugv" in self.agents:
            raw = actions["ugv"]
            arr = np.asarray(raw)
            if arr.shape not in ((), (1,)) or arr.dtype.kind not in "iu":
                if arr.shape in ((), (1,)) and arr.dtype.kind == "f" and np.isfinite(arr).all() and float(arr.reshape(-1)[0]).is_integer():
                    arr = arr.astype(np.int64)
                else:
                    raise ValueError(f"actions['ugv']: expected one integer in 0..{UGV_NUM_ACTIONS - 1}, got {raw!r}")
            v = int(arr.reshape(-1)[0])
            if not 0 <= v < UGV_NUM_ACTIONS:
                raise ValueError(f"actions['ugv']: {v} is outside 0..{UGV_NUM_ACTIONS - 1}")
            out["ugv"] = v
        return out

    def _check_commands(self, commands: dict) -> dict:
        """World commands: what each vehicle's autopilot executes this step."""
        self._check_agents(commands, "commands")
        for a in self.agents:
            c = commands[a]
            if c is HOLD:
                continue
            if a == "uav":
                if not isinstance(c, RateThrustCommand):
                    raise ValueError(f"commands['uav']: expected HOLD or a RateThrustCommand, got {c!r}")
                vals = (c.roll_rate, c.pitch_rate, c.yaw_rate, c.thrust)
                if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
                    raise ValueError(f"commands['uav']: non-finite command {c!r}")
                if not 0.0 <= c.thrust <= 1.0:
                    raise ValueError(f"commands['uav']: thrust {c.thrust!r} outside 0..1")
            else:
                if not isinstance(c, UGVVelocity):
                    raise ValueError(f"commands['ugv']: expected HOLD or a UGVVelocity, got {c!r}")
                if not (math.isfinite(c.speed) and math.isfinite(c.yaw_rate)):
                    raise ValueError(f"commands['ugv']: non-finite velocity {c!r}")
        return {a: commands[a] for a in self.agents}

    def _uav_command(self, action: np.ndarray) -> RateThrustCommand:
        cmd = action_to_command(action, self.command_scales)
        if not self.use_mavlink:
            return cmd
        frame = self.encoder.encode(cmd, int(self.t * self.dt * 1000) & 0xFFFFFFFF)
        got = self.decoder.decode(frame)
        if not got:  # the autopilot holds the last valid setpoint, as PX4/ArduPilot do
            self.mavlink_dropped += 1
            return self._last_cmd
        return got[-1]

    def step(self, actions: dict):
        """PettingZoo's step: one action per active agent, from its declared action space."""
        if not self.agents:
            raise ValueError("step() called on a finished episode: call reset() first")
        return self._advance(self._check_actions(actions))

    def step_commands(self, commands: dict):
        """The world's step driven by the vehicles' autopilots (the SITLs, ``deploy.sitl``): per
        active agent ``HOLD`` (the autopilot holds: no motion), for the UAV a `RateThrustCommand`
        (decoded from a received SET_ATTITUDE_TARGET), for the UGV a `UGVVelocity` (from
        SET_POSITION_TARGET_LOCAL_NED). Same episode rules, rewards and returns as ``step``."""
        if not self.agents:
            raise ValueError("step_commands() called on a finished episode: call reset() first")
        return self._advance(self._check_commands(commands))

    def _advance(self, acts: dict):
        """One control tick of the world with checked actions or commands (``acts``)."""
        L, W, P, R = self.layout, self.world, self.uav_params, self.rewards
        dt = self.dt
        self.t += 1
        rewards: dict[str, float] = {}
        term = {a: False for a in self.agents}
        trunc = {a: False for a in self.agents}
        u, g = self.uav, self.ugv
        uav_collided = ugv_collided = uav_arrived = ugv_arrived = False
        # --- UAV
        if "uav" in self.agents:
            act = acts["uav"]
            x0, y0, d0 = u.x, u.y, self._uav_d
            if act is HOLD:  # the autopilot holds: no motion, nothing new to collide with
                u.vx = u.vy = u.vz = u.p = u.q = u.r = 0.0
                uav_collided = False
            else:
                cmd = act if isinstance(act, RateThrustCommand) else self._uav_command(act)
                self._last_cmd = cmd
                if self._cmd_queue:  # control latency: what acts now was sent `latency` steps ago
                    self._cmd_queue.append(cmd)
                    self.dyn.step(u, self._cmd_queue.popleft(), dt)
                else:
                    self.dyn.step(u, cmd, dt)
                bottom = u.altitude - P.half_height
                uav_collided = (bottom <= 0.0 or u.altitude + P.half_height >= L.tunnel_height
                                or W.body_collides((x0, y0), (u.x, u.y), P.radius, bottom))
                self.uav_prev_action = (command_to_action(cmd, self.command_scales)
                                        if isinstance(act, RateThrustCommand) else act.astype(np.float32))
            self._uav_d = self._dist(u.x, u.y)
            uav_arrived = (not uav_collided) and self._uav_d < L.theta_1
            terms = uav_terms(R, x_prev=x0, x=u.x, d_prev=d0, d_t=self._uav_d, x_cross=L.x_cross,
                              d_cross=self.d_cross, arrived=uav_arrived, collided=uav_collided)
            rewards["uav"] = sum(terms.values())
            self.trajectory["uav"].append((u.x, u.y, u.altitude))
        # --- UGV
        if "ugv" in self.agents:
            a = acts["ugv"]
            x0, y0, d0 = g.x, g.y, self._ugv_d
            if a is HOLD:
                g.speed = 0.0
            elif isinstance(a, UGVVelocity):
                ugv_move(g, a.speed, a.yaw_rate, dt)
                self.ugv_prev_action = _table_index(a, self.ugv_params)
            else:
                ugv_step(g, a, self.ugv_params, dt)
                self.ugv_prev_action = a
            ugv_collided = W.body_collides((x0, y0), (g.x, g.y), self.ugv_params.radius, 0.0)
            self._ugv_d = self._dist(g.x, g.y)
            ugv_arrived = (not ugv_collided) and self._ugv_d < L.theta_1
            terms = ugv_terms(R, x_prev=x0, x=g.x, d_prev=d0, d_t=self._ugv_d, x_cross=L.x_cross,
                              d_cross=self.d_cross, d_to_uav=math.hypot(u.x - g.x, u.y - g.y),
                              theta_2=L.theta_2, x_uav=u.x, arrived=ugv_arrived, collided=ugv_collided)
            rewards["ugv"] = sum(terms.values())
            self.trajectory["ugv"].append((g.x, g.y))
        W.space.step(dt)
        # --- episode bookkeeping
        if "uav" in self.agents:
            self.outcome["uav"]["arrived"] = uav_arrived
            self.outcome["uav"]["collided"] = uav_collided
            if uav_arrived or uav_collided:
                term["uav"] = True
                u.vx = u.vy = u.vz = 0.0  # holds position over the victim
        if "ugv" in self.agents:
            self.outcome["ugv"]["arrived"] = ugv_arrived
            self.outcome["ugv"]["collided"] = ugv_collided
            if ugv_arrived or ugv_collided:
                term["ugv"] = True  # the UAV flies on: its own episode ends on its own terms
            if uav_collided and not term["ugv"]:
                trunc["ugv"] = True
        if self.t >= self.max_steps:
            for a in self.agents:
                if not term[a]:
                    trunc[a] = True
                    self.outcome[a]["timeout"] = True
        for a, r in rewards.items():
            self.returns[a] += r
        obs = {a: self._observe(a) for a in self.agents}
        if self._uav_frames is not None and "uav" in obs:
            obs["uav"] = self._uav_frames.push(obs["uav"])
        infos = {a: self._info(a) for a in self.agents}
        self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        return obs, rewards, term, trunc, infos

    # ------------------------------------------------------------------ sensing
    def _ranges(self, agent: str) -> tuple[Any, ...]:
        """The agent's beams now, as fractions of their range (1 = nothing within range): UAV
        (forward, down, victim flags), UGV (lidar,). A randomised vehicle's sensor noise is drawn
        here, so each call is one reading."""
        L, W = self.layout, self.world
        if agent == "uav":
            u = self.uav
            yaw, alt = u.yaw, u.altitude
            forward = W.lidar(u.x, u.y, yaw, _FWD, L.uav_forward_range, alt)
            down, victim = [], []
            for az in _DOWN:
                d, v = W.down_beam(u.x, u.y, alt, yaw + az, self._tilt, L.uav_down_range)
                down.append(d)
                victim.append(1.0 if v else 0.0)
            if self.vehicle is not None:
                forward, _ = self._sense(forward, L.uav_forward_range)
                down, lost = self._sense(down, L.uav_down_range)
                victim = [0.0 if gone else f for f, gone in zip(victim, lost)]  # no return, no detection
            return forward, down, victim
        if agent != "ugv":
            raise ValueError(f"agent: {agent!r} is not one of {self.possible_agents}")
        g = self.ugv
        ranges = W.lidar(g.x, g.y, g.yaw, _UGV, L.ugv_lidar_range, L.ugv_lidar_height)
        if self.vehicle is not None:
            ranges, _ = self._sense(ranges, L.ugv_lidar_range)
        return (ranges,)

    def _estimated_xy(self, x: float, y: float) -> tuple[float, float]:
        """A world (x, y) as the vehicles' position estimates read it: shifted by this episode's
        frame offset (both vehicles share the frame, so vectors between them do not move)."""
        if self.vehicle is None:
            return x, y
        ox, oy = self.vehicle.position_offset
        return x + ox, y + oy

    def _observe(self, agent: str) -> np.ndarray:
        if agent == "uav":
            u = self.uav
            forward, down, victim = self._ranges("uav")
            return uav_observation(forward, down, victim, (*self._estimated_xy(u.x, u.y), u.altitude),
                                   (u.qw, u.qx, u.qy, u.qz), self.uav_prev_action)
        g, u = self.ugv, self.uav
        (ranges,) = self._ranges(agent)
        return ugv_observation(ranges, self._estimated_xy(g.x, g.y), g.yaw, self._estimated_xy(u.x, u.y),
                               self.ugv_prev_action)

    def sensors(self, agent: str) -> UAVReadings | UGVReadings:
        """What ``agent``'s sensors and estimator read now, in metres and radians: the readings its
        observation is built from (one reading: a randomised vehicle's noise is drawn anew).
        Ranges are the observation's float32 fractions times the beam's range, so telemetry
        rounded to the wire's centimetre is the nearest centimetre to what the policy sees."""
        L = self.layout
        if agent == "uav":
            forward, down, victim = self._ranges("uav")
            u = self.uav
            w, x, y, z = u.qw, u.qx, u.qy, u.qz
            roll, pitch, yaw = roll_pitch_yaw_rad(w, x, y, z)
            fr, dr = L.uav_forward_range, L.uav_down_range
            return UAVReadings(
                forward_ranges_m=_metres(forward, fr), forward_max_range_m=fr,
                down_ranges_m=_metres(down, dr), down_max_range_m=dr,
                down_victim=tuple(bool(v > 0.5) for v in victim),
                position_m=(*self._estimated_xy(u.x, u.y), u.z), velocity_m_s=(u.vx, u.vy, u.vz), quaternion=(w, x, y, z),
                body_rates_rad_s=(u.p, u.q, u.r),
                roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw)
        (ranges,) = self._ranges(agent)
        g, lr = self.ugv, L.ugv_lidar_range
        c, s = math.cos(g.yaw), math.sin(g.yaw)
        return UGVReadings(ranges_m=_metres(ranges, lr), max_range_m=lr, position_m=(*self._estimated_xy(g.x, g.y), 0.0),
                           velocity_m_s=(g.speed * c, g.speed * s, 0.0), yaw_rad=g.yaw, forward_speed_m_s=g.speed)

    @property
    def task_success(self) -> bool:
        """Stage 1: the UAV arrived; stage 2: the UGV reached the victim (the paper's Table III)."""
        return self.outcome["uav"]["arrived"] if self.stage == 1 else self.outcome["ugv"]["arrived"]

    def _info(self, agent: str) -> dict[str, Any]:
        o = self.outcome[agent]
        success = self.task_success
        return {"arrived": o["arrived"], "collided": o["collided"], "timeout": o["timeout"],
                "victim_branch": self.victim_branch, "success": success, "episode_return": self.returns[agent],
                "t": self.t}

    # ------------------------------------------------------------------ render
    def render(self):
        if self.render_mode is None:
            return None
        from minesar.sim.drawing import render_rgb
        return render_rgb(self.layout, self.victim_branch, self.world.obstacles, self.trajectory,
                          f"t={self.t * self.dt:.1f}s stage {self.stage}")

    def close(self) -> None:
        pass

    def state(self) -> np.ndarray:
        u, g = self.uav, self.ugv
        return np.array([u.x, u.y, u.altitude, u.vx, u.vy, u.vz, u.qw, u.qx, u.qy, u.qz, g.x, g.y, g.yaw,
                         self.victim[0], self.victim[1]], np.float32)


_ENV_KWARGS = {"rewards", "uav_params", "ugv_params", "command_scales", "mavlink", "randomize_layout",
               "randomize_obstacles", "randomize_mine", "vehicle_randomization", "uav_history_steps",
               "uav_history_blank_past"}
_LAYOUT_FIELDS = {f.name for f in dataclasses.fields(Layout)}


def make_env(layout: str | Layout = "original", stage: int = 2, seed: int | None = None,
             render_mode: str | None = None, **overrides: Any) -> MineEnv:
    """Build the env. ``overrides`` may name any Layout field (``tunnel_width=12``), ``shaping``
    ("potential" | "literal"), or one of: rewards, uav_params, ugv_params, command_scales,
    mavlink, randomize_layout, randomize_obstacles, randomize_mine, vehicle_randomization,
    uav_history_steps, uav_history_blank_past. Anything
    else is refused."""
    lay_over = {k: v for k, v in overrides.items() if k in _LAYOUT_FIELDS}
    env_kw = {k: v for k, v in overrides.items() if k in _ENV_KWARGS}
    shaping = overrides.get("shaping")
    unknown = sorted(set(overrides) - _LAYOUT_FIELDS - _ENV_KWARGS - {"shaping"})
    if unknown:
        raise ValueError(f"make_env: unknown override(s) {unknown}")
    if shaping is not None:
        base = env_kw.get("rewards") or RewardParams()
        env_kw["rewards"] = dataclasses.replace(base, shaping=shaping)
    lay = load_layout(layout, **lay_over) if (lay_over or not isinstance(layout, Layout)) else layout
    return MineEnv(lay, stage=stage, seed=seed, render_mode=render_mode, **env_kw)
