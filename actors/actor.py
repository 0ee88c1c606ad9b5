"""One actor process: K envs, batched single-thread inference, segments out over Zenoh.

Life cycle: open a session (this process was started with spawn), declare the liveliness
token ``alive/<actor_id>``, fetch the latest weights from the learner's queryable (retrying
while the learner is away), then loop: adopt newer weights from the publisher, collect one
time horizon, publish each segment (BLOCK + RELIABLE), publish a status now and then.
After its share of the fleet's pace (the learner's ask, in every weights message) of samples of the agent the learner is short of
(`actors.pacing.stage_progress`) on one policy version it waits for the next
(`actors.pacing.VersionPacer`), so what it sends is still fresh when the learner reads it.
While no learner is subscribed the actor waits instead of stepping, keeping its envs and
episodes where they are; Zenoh reconnects by itself when the learner comes back.
"""
from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from minesar.wire.counters import LineBudget

log = logging.getLogger("minesar.actor")


@dataclass
class ActorOptions:
    actor_id: str
    run_id: str
    connect: list[str]
    envs: int = 8
    seed: int = 0
    horizon: int = 64
    auth: str | None = None     # one-line "user:password" file
    tls: str | None = None      # YAML: root_ca, cert, key, mtls
    status_every_s: float = 5.0
    connect_check_s: float = 3.0  # say "no session with ..." after this long without a transport
    # flow control (actors/pacing.py): samples this actor collects per policy version before
    # waiting for the next (0: no limit; None: its share, over fleet_actors, of the pace the
    # learner's weights ask for, i.e. 1.5 of the run's buffers), and how long it waits at most
    steps_per_version: int | None = None
    fleet_actors: int = 1            # actors sharing the learner's pace (this machine's, by default)
    pace_patience_s: float = 30.0
    weights_query_after_s: float = 2.0  # a pacing wait this long queries the latest weights (a message may be dropped)
    # what this actor's command line said of the env (EnvConfig fields; empty: nothing). The env
    # itself comes from the learner with the weights; flags that contradict it are refused.
    env_flags: dict[str, Any] = field(default_factory=dict)


# exit status of an actor refused for env flags that contradict the learner's run: the
# supervisor does not restart it (a restart would be refused again)
EXIT_ENV_CONFLICT = 3


class EnvConflict(RuntimeError):
    """This actor's env flags contradict the env of the learner's run."""


class Actor:
    def __init__(self, opts: ActorOptions, make_collector: Callable[[Any], Any] | None = None) -> None:
        """``make_collector(env_config)`` builds the envs once the learner's env is known
        (default: a `minesar.collector.Collector` of ``opts.envs`` envs)."""
        self.opts = opts
        self._make_collector = make_collector or self._collector
        self.col: Any = None   # built from the first weights message's env
        self._env_seen: tuple[Any, Any] = (None, None)  # (the last env message, its EnvConfig)
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self._pending: bytes | None = None
        self.version = -1
        self.published = 0
        self.samples_published = 0  # segment samples put on the wire (the soak accounts for them)
        self.agent_samples = {"uav": 0, "ugv": 0}  # the same, per agent (what the pacer counts)
        self.bad_weights = 0
        self.bad_weights_by_reason: dict[str, int] = {}
        self.weights_superseded = 0  # newer weights arrived before the last were read
        self.weights_queried = 0     # weights fetched by a query during a long pacing wait
        self._weights_log = LineBudget(per_window=3)  # a flood of bad weights writes 3 lines a minute
        self.weights_arrived = threading.Event()  # wakes a pacing wait
        from actors.pacing import FLEET_STEPS_PER_VERSION, VersionPacer
        # until the learner's pace arrives (a learner that sends none), the paper's buffers' budget
        first = opts.steps_per_version if opts.steps_per_version is not None else self._share(FLEET_STEPS_PER_VERSION)
        self.pacer = VersionPacer(first, opts.pace_patience_s)

    def _on_weights(self, sample) -> None:
        """On a Zenoh thread. Only the newest message is kept (one payload, at most the weights
        size cap): its size is checked before the copy and its frame (header and CRC32C, ~50 us
        a MB) before it replaces the one waiting, so a flood of junk on ``weights`` costs neither
        memory nor the good message still waiting. A message replaced unread is counted
        (``superseded``), not bad."""
        from minesar.wire import WireError
        from minesar.wire.frame import open_frame
        from minesar.wire.messages import MAX_MESSAGE_BYTES
        limit = MAX_MESSAGE_BYTES["weights"]
        n = len(sample.payload)
        if n > limit:
            self._drop_weights("too_large", f"weights: {n} bytes > {limit}")
            return
        data = sample.payload.to_bytes()
        try:
            open_frame(data, "weights", limit)
        except WireError as e:
            self._drop_weights(e.reason, str(e))
            return
        with self._lock:
            if self._pending is not None:
                self.weights_superseded += 1
            self._pending = data
        self.weights_arrived.set()

    def _collector(self, env) -> Any:
        from minesar.collector import Collector
        return Collector(env, num_envs=self.opts.envs, stage=1, seed=self.opts.seed)

    def _env_for(self, msg) -> Any:
        """The env to step: the learner's (``msg.env``), checked against this actor's flags.
        A learner that sends none (an older one) leaves the flags, or the defaults, in charge."""
        from minesar.sim.env_config import EnvConfig
        flags = self.opts.env_flags
        if msg.env is None:
            return EnvConfig.from_dict(flags, where="actor flags")
        if msg.env == self._env_seen[0]:
            return self._env_seen[1]  # every weights message carries the same env: check it once
        env = EnvConfig.from_wire(msg.env)
        clash = env.conflicts(flags)
        if clash:
            raise EnvConflict(f"{self.opts.actor_id}: refused: this actor's env flags contradict the learner's run "
                              f"{msg.run_id!r}: {'; '.join(clash)}. The env travels with the run: start the actor "
                              f"without env flags (it takes the learner's), or restart the learner with that env")
        self._env_seen = (msg.env, env)
        return env

    def _share(self, fleet_total: int) -> int:
        from actors.pacing import fleet_share
        return fleet_share(fleet_total, self.opts.fleet_actors, self.opts.envs * self.opts.horizon)

    def _follow_pace(self, pace: int | None) -> None:
        """Budget this actor's pacing by the learner's ask, unless its command line fixed one."""
        if self.opts.steps_per_version is None and pace is not None:
            budget = self._share(pace)
            if budget != self.pacer.budget:
                log.info("%s: pacing at %d samples per policy version (the learner's %d over %d actors)",
                         self.opts.actor_id, budget, pace, self.opts.fleet_actors)
                self.pacer.budget = budget

    def _adopt(self) -> bool:
        """Install the newest weights received, if any, building (or, when the learner's env
        changed, rebuilding) the envs first. A message that fails the wire check, carries an
        env that is not valid, or that the policies still refuse, is dropped and counted
        (``bad_weights``, sent in every status); the actor keeps the policy it has and goes on.
        Raises `EnvConflict` when this actor's env flags contradict the learner's env."""
        from minesar.collector import check_policy_widths
        from minesar.nn.policy import Policy
        from minesar.sim.env_config import EnvConfigError
        from minesar.wire.policy_state import policies_from_message
        from minesar.wire import WireError, decode_weights
        with self._lock:
            data, self._pending = self._pending, None
        if data is None:
            return False
        try:
            msg = decode_weights(data, self.opts.run_id)
        except WireError as e:
            self._drop_weights(e.reason, str(e))
            return False
        try:
            env = self._env_for(msg)
        except EnvConfigError as e:
            self._drop_weights("env", str(e)[:300])
            return False
        if self.col is not None and msg.version == self.version and msg.stage == self.col.stage \
                and env == self.col.env_config:
            return False
        states = policies_from_message(msg)
        try:
            # build every policy aside first: a refusal must not leave some agents replaced
            for agent, st in states.items():
                Policy.from_state(st, agent, source=f"weights v{msg.version}[{agent}]")
            check_policy_widths(states, env, source=f"weights v{msg.version}")   # and each takes its env's width
        except Exception as e:  # noqa: BLE001 - whatever the policy refuses, this actor goes on
            self._drop_weights("install", f"{type(e).__name__}: {str(e)[:200]}")
            return False
        if self.col is None or env != self.col.env_config:
            if self.col is not None:
                log.warning("%s: the learner's env changed to %s: rebuilding the envs", self.opts.actor_id,
                            env.describe())
            else:
                log.info("%s: env from the learner: %s", self.opts.actor_id, env.describe())
            self.col = self._make_collector(env)
        # any other version is adopted: after a learner restart from a checkpoint it may be lower
        self.col.set_weights(states, msg.version, msg.stage)
        self.version = msg.version
        self._follow_pace(msg.pace)
        return True

    def _drop_weights(self, reason: str, detail: str) -> None:
        with self._lock:  # Zenoh threads and the main loop both drop
            self.bad_weights += 1
            self.bad_weights_by_reason[reason] = self.bad_weights_by_reason.get(reason, 0) + 1
        if self._weights_log.allow():
            log.warning("%s: dropped a weights message (%s), keeping policy version %d (%d dropped so far)",
                        self.opts.actor_id, detail, self.version, self.bad_weights)
        quiet = self._weights_log.take_suppressed()
        if quiet:
            log.warning("%s: %d more weights messages dropped in the last minute (only counted; by reason: %s)",
                        self.opts.actor_id, quiet, dict(self.bad_weights_by_reason))

    def run(self) -> None:
        import torch
        torch.set_num_threads(1)
        from minesar.wire import encode_segment, encode_status
        from minesar.wire.security import zenoh_config
        from minesar.wire.session import declare_publisher, get_latest, open_session, wait_connected
        from minesar.wire.topics import alive_key, stats_key, traj_key, weights_key
        from actors.pacing import stage_progress
        o = self.opts
        pacer = self.pacer
        zc = zenoh_config(connect=o.connect, auth_credentials=o.auth, tls=o.tls)
        from minesar.wire.messages import MAX_MESSAGE_BYTES
        zc.rx_max_message_bytes = MAX_MESSAGE_BYTES["weights"] + 2**20  # nothing larger is reassembled
        session = open_session(zc)
        opened = time.monotonic()
        try:
            token = session.liveliness().declare_token(alive_key(o.run_id, o.actor_id))
            sub = session.declare_subscriber(weights_key(o.run_id), self._on_weights)
            pubs = {a: declare_publisher(session, traj_key(o.run_id, a, o.actor_id)) for a in ("uav", "ugv")}
            status_pub = declare_publisher(session, stats_key(o.run_id, o.actor_id), reliable=False)
            # the latest weights, from the queryable; wait for a learner if there is none yet
            where = ",".join(o.connect)
            while not self.stop.is_set() and self.version < 0:
                # the first check counts from the session's opening (building the envs took some of it)
                if not wait_connected(session, timeout=max(0.1, opened + o.connect_check_s - time.monotonic())):
                    opened = time.monotonic()
                    # zenoh keeps retrying by itself; say why nothing happens instead of waiting silently
                    log.warning("%s: no session with %s: unreachable or credentials refused (retrying)",
                                o.actor_id, where)
                    continue
                data = get_latest(session, weights_key(o.run_id), timeout=2.0)
                if data is not None:
                    with self._lock:
                        if self._pending is None:
                            self._pending = data
                if not self._adopt() and self.version < 0:
                    log.info("%s: connected to %s, waiting for the learner's weights", o.actor_id, where)
                    time.sleep(1.0)
            if self.version < 0:
                return  # stopped before any weights came
            col = self.col
            log.info("%s: started at policy version %d, stage %d", o.actor_id, self.version, col.stage)
            last_status = time.monotonic()
            t0, steps0 = time.monotonic(), col.env_steps
            last_query = 0.0
            while not self.stop.is_set():
                self._adopt()
                col = self.col  # rebuilt if the learner's env changed
                if not pubs["uav"].matching_status.matching:
                    time.sleep(0.2)  # no learner listening: keep our place, do not step
                    continue
                if pacer.should_wait((self.version, col.stage), stage_progress(self.agent_samples, col.stage)):
                    self.weights_arrived.wait(0.05)  # this version's budget is spent
                    self.weights_arrived.clear()
                    # weights are published DROP where a subscriber's queue is full: ask for the
                    # latest when waiting this long, rather than until patience runs out
                    if pacer.waiting_since is not None and time.monotonic() - max(
                            pacer.waiting_since, last_query) > o.weights_query_after_s:
                        last_query = time.monotonic()
                        data = get_latest(session, weights_key(o.run_id), timeout=1.0)
                        if data is not None:
                            with self._lock:
                                if self._pending is None:
                                    self._pending = data
                            self.weights_queried += 1
                    continue
                segs, stats = col.collect(o.horizon)
                attach_episodes(segs, stats)
                for seg in segs:
                    pubs[seg.agent].put(encode_segment(o.run_id, o.actor_id, seg, obs_dim=col.obs_dims[seg.agent]))
                    self.published += 1
                    self.samples_published += len(seg)
                    self.agent_samples[seg.agent] += len(seg)
                now = time.monotonic()
                if now - last_status >= o.status_every_s:
                    sps = (col.env_steps - steps0) / max(1e-9, now - t0)
                    status_pub.put(encode_status(o.run_id, o.actor_id, env_steps=col.env_steps,
                                                 episodes=len(stats), sps=sps, policy_version=self.version,
                                                 extra={"bad_weights": self.bad_weights,
                                                        "weights_superseded": self.weights_superseded,
                                                        "weights_queried": self.weights_queried,
                                                        "samples_published": self.samples_published,
                                                        "pace_waits": pacer.waits,
                                                        "pace_timeouts": pacer.timeouts,
                                                        "pace_waited_s": round(pacer.waited_s, 1),
                                                        "randomize_layout": int(col.env_config.randomize == "layout"),
                                                        "randomize_obstacles": int(
                                                            col.env_config.randomize == "obstacles"),
                                                        "randomize_mine": int(col.env_config.randomize == "mine"),
                                                        "randomize_vehicle": int(col.env_config.randomize_vehicle)}))
                    last_status = now
        finally:
            try:
                token.undeclare()  # type: ignore[possibly-undefined]
                sub.undeclare()  # type: ignore[possibly-undefined]
            except Exception:  # pragma: no cover
                pass
            session.close()


def attach_episodes(segments: list, episodes: list) -> None:
    """Finished-episode stats travel inside segments; a segment carries at most len(segment)
    of them (the wire's rule). Every episode ended inside some segment, so they always fit."""
    i = 0
    for seg in segments:
        take = episodes[i: i + len(seg)]
        seg.episodes = list(take)
        i += len(take)
    if i < len(episodes):  # pragma: no cover - impossible by construction; keep the counts honest
        raise RuntimeError(f"{len(episodes) - i} episode stats did not fit the segments")


def actor_main(opts: ActorOptions) -> None:
    """Entry point of a spawned actor process."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    actor = Actor(opts)

    def _stop(signum, frame):  # noqa: ARG001
        actor.stop.set()
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        actor.run()
    except EnvConflict as e:
        log.error("%s", e)
        raise SystemExit(EXIT_ENV_CONFLICT) from None
