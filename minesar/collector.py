"""Step K envs in lockstep with batched policy inference and cut the experience into
`Segment`s. The one rollout loop every path shares: the in-process driver's worker
processes and the Zenoh actors both wrap a `Collector`, so what the learner receives
does not depend on the transport.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from minesar.nn.policy import Policy
from minesar.segment import EpisodeStat, Segment
from minesar.sim.env_config import EnvConfig
from minesar.sim.spec import ACTION_SPECS, AGENTS, stage_agents


@dataclass
class _Buffer:
    obs: list
    actions: list
    logp: list
    rewards: list
    terminated: list
    truncated: list
    next_obs: list

    @classmethod
    def empty(cls) -> "_Buffer":
        return cls([], [], [], [], [], [], [])

    def __len__(self) -> int:
        return len(self.obs)


def check_policy_widths(states: Mapping[str, Mapping[str, Any]], env: EnvConfig, source: str = "weights") -> None:
    """Each policy state must take the observation ``env`` gives its agent (`EnvConfig.check_obs_widths`)."""
    env.check_obs_widths({agent: int(st["obs_dim"]) for agent, st in states.items()}, source)


class Collector:
    def __init__(self, env: EnvConfig | str = "original", num_envs: int = 8, stage: int = 1, seed: int = 0,
                 deterministic: bool = False) -> None:
        """``env``: the run's `EnvConfig` (a layout name means that layout, fixed)."""
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        self.env_config = env if isinstance(env, EnvConfig) else EnvConfig(layout=env).validate()
        self.layout = self.env_config.layout
        self.obs_dims = self.env_config.obs_dims()
        self.stage = stage
        self.deterministic = deterministic
        self.seed = seed
        self._base = base = self.env_config.load_layout()  # once, not per env
        self.envs = [self.env_config.make_env(stage=stage, seed=seed + i, layout=base) for i in range(num_envs)]
        self.policies: dict[str, Policy] = {}
        self.policy_version = -1
        self.obs: list[dict[str, np.ndarray]] = []
        self.ep_return = [{a: 0.0 for a in AGENTS} for _ in self.envs]
        self.ep_len = [{a: 0 for a in AGENTS} for _ in self.envs]
        self.buffers = [{a: _Buffer.empty() for a in AGENTS} for _ in self.envs]
        self.pending_stats: list[EpisodeStat] = []
        self.env_steps = 0
        for i, env in enumerate(self.envs):
            o, _ = env.reset(seed=seed + i)
            self.obs.append(o)

    # ------------------------------------------------------------------ weights
    def set_weights(self, states: Mapping[str, Mapping[str, Any]], version: int, stage: int) -> None:
        """Install the learner's policies (``{agent: policy_state}``) and follow its stage."""
        check_policy_widths(states, self.env_config)
        for agent, st in states.items():
            if agent in self.policies:
                self.policies[agent].load_state(st)
            else:
                pol = Policy.from_state(st, agent)
                pol.seed([abs(int(self.seed)), AGENTS.index(agent)])  # reproducible sampling per collector
                self.policies[agent] = pol
        self.policy_version = int(version)
        if stage != self.stage:
            self._switch_stage(stage)

    def _switch_stage(self, stage: int) -> None:
        """Episodes in flight belong to the old stage: cut them and start afresh. Where the env
        changes with the stage (``EnvConfig.stage2_ranges``, a curriculum; the UAV's past frames
        from ``uav_history_from_stage``) the envs are built anew for the new stage, seeded apart
        from every earlier stage's envs."""
        rebuild = self.env_config.env_kwargs(stage) != self.env_config.env_kwargs(self.stage)
        self.stage = stage
        for i, env in enumerate(self.envs):
            if rebuild:
                self.envs[i] = env = self.env_config.make_env(stage=stage, seed=self.seed + stage * len(self.envs) + i,
                                                              layout=self._base)
            env.stage = stage
            o, _ = env.reset()
            self.obs[i] = o
            self.ep_return[i] = {a: 0.0 for a in AGENTS}
            self.ep_len[i] = {a: 0 for a in AGENTS}

    # ------------------------------------------------------------------ rollout
    def collect(self, steps: int) -> tuple[list[Segment], list[EpisodeStat]]:
        """Advance every env ``steps`` times; return the segments (one per env and agent, at most
        ``steps`` long) and the episodes that finished."""
        for agent in stage_agents(self.stage):
            if agent not in self.policies:
                raise RuntimeError(f"collector: no weights for {agent!r} yet (stage {self.stage})")
        for _ in range(steps):
            self._step_all()
        segments = self._flush()
        stats, self.pending_stats = self.pending_stats, []
        return segments, stats

    def _step_all(self) -> None:
        envs = self.envs
        actions: list[dict[str, Any]] = [{} for _ in envs]
        chosen: dict[str, tuple[list[int], np.ndarray, np.ndarray, np.ndarray]] = {}
        for agent in AGENTS:
            idx = [i for i, env in enumerate(envs) if agent in env.agents]
            if not idx:
                continue
            batch = np.stack([self.obs[i][agent] for i in idx])
            acts, logp = self.policies[agent].act_with_logp(batch, self.deterministic)
            chosen[agent] = (idx, batch, acts, logp)
            cont = ACTION_SPECS[agent].is_continuous
            for k, i in enumerate(idx):
                actions[i][agent] = acts[k] if cont else int(acts[k])
        for i, env in enumerate(envs):
            nobs, rew, term, trunc, infos = env.step(actions[i])
            self.env_steps += 1
            for agent in rew:
                buf = self.buffers[i][agent]
                self.ep_return[i][agent] += rew[agent]
                self.ep_len[i][agent] += 1
                if term[agent] or trunc[agent]:
                    inf = infos[agent]
                    self.pending_stats.append(EpisodeStat(
                        agent=agent, ret=float(self.ep_return[i][agent]), length=self.ep_len[i][agent],
                        arrived=bool(inf["arrived"]), collided=bool(inf["collided"]), timeout=bool(inf["timeout"]),
                        success=bool(env.task_success)))
                    self.ep_return[i][agent] = 0.0
                    self.ep_len[i][agent] = 0
                buf.rewards.append(rew[agent])
                buf.terminated.append(term[agent])
                buf.truncated.append(trunc[agent])
                buf.next_obs.append(nobs[agent])
            self.obs[i] = {**self.obs[i], **nobs}
            if not env.agents:
                o, _ = env.reset()
                self.obs[i] = o
        for agent, (idx, batch, acts, logp) in chosen.items():
            for k, i in enumerate(idx):
                buf = self.buffers[i][agent]
                buf.obs.append(batch[k])
                buf.actions.append(acts[k])
                buf.logp.append(logp[k])

    def _flush(self) -> list[Segment]:
        out: list[Segment] = []
        for bufs in self.buffers:
            for agent, buf in bufs.items():
                if len(buf) == 0:
                    continue
                cont = ACTION_SPECS[agent].is_continuous
                seg = Segment(
                    agent=agent,
                    obs=np.asarray(buf.obs, np.float32).reshape(-1, self.obs_dims[agent]),
                    actions=(np.asarray(buf.actions, np.float32).reshape(-1, ACTION_SPECS[agent].dim) if cont
                             else np.asarray(buf.actions, np.int64).reshape(-1)),
                    logp=np.asarray(buf.logp, np.float32),
                    rewards=np.asarray(buf.rewards, np.float32),
                    terminated=np.asarray(buf.terminated, bool),
                    truncated=np.asarray(buf.truncated, bool),
                    next_obs=np.asarray(buf.next_obs, np.float32).reshape(-1, self.obs_dims[agent]),
                    policy_version=self.policy_version,
                    stage=self.stage,
                )
                out.append(seg)
                bufs[agent] = _Buffer.empty()
        # episode stats travel with the first segment of the batch (the wire carries them there too)
        return out
